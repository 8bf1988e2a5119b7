"""``mocap experiment``: schema, grid expansion, cached and resumed runs, tables and plots, Ray."""

import csv
import json
import shutil
from pathlib import Path

import pytest
import yaml

from mocap.errors import ConfigError
from mocap.experiment import load_experiment, plan, resolve_variants, run_experiment

ROOT = Path(__file__).resolve().parents[1]
#: the tracker at its cheapest: a few annealing iterations, few particles, one refinement round
TINY_SET = {
    "sampler.isa.iterations": 2, "sampler.isa.extra_particles": 6, "refine.outer_iterations": 1,
    "refine.sweeps": 10, "window.stride": 3, "checkpoint_every": 1,
}


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread: on the shared 2-core machine more threads only contend."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def write_experiment(folder: Path, take: Path, variants: dict, frames=(0, 3), **extra) -> Path:
    data = {
        "name": "tiny", "note": "a tiny grid for the tests",
        "takes": {"folders": [str(take)]},
        "set": TINY_SET,
        "track": {"frames": list(frames), "init": "gt", "shape": "true"},
        "variants": variants,
        **extra,
    }
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "exp.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_file(path: Path, out: Path, **kw):
    spec, here = load_experiment(path)
    return run_experiment(spec, here, out, progress=False, log=lambda *_: None, **kw)


# ----------------------------------------------------------------------------- schema and expansion


def test_schema_errors_name_the_key(tmp_path, tiny_take):
    from mocap.experiment.takes import resolve_takes

    bad = [
        ({"variantz": {}}, "variantz"),
        ({"variants": {"a": {"sett": {}}}}, "variants.a.sett"),
        ({"variants": {"a": {"set": {"sampler.isa.iteratons": 3}}}}, "iteratons"),
        ({"variants": {"a": {"set": {"sampler.enabled": "yes"}}}}, "sampler.enabled"),
        ({"variants": {"a": {"method": "nosuch"}}}, "nosuch"),
        ({"variants": {"a": {}}, "track": {"init": "maybe"}}, "track.init"),
        ({"variants": {"a": {"track": {"cameras": True}}}}, "cameras"),
        ({"variants": {"a": {}}, "metrics": {"lost_cm": "ten"}}, "metrics.lost_cm"),
        ({"variants": {}}, "variants"),
        ({"variants": {"a": {}, "b": {"label": "a"}}}, "label 'a'"),
        ({"variants": {"a": {}}, "track": {"frames": [5, 2]}}, "track.frames"),
        ({"variants": {"a": {}}, "takes": {"folders": ["/no/such/take"]}}, "/no/such/take"),
    ]
    for extra, needle in bad:
        data = {"takes": {"folders": [str(tiny_take)]}, **extra}
        p = tmp_path / "bad.yaml"
        p.write_text(yaml.safe_dump(data))
        with pytest.raises(ConfigError) as e:
            spec, here = load_experiment(p)
            resolve_variants(spec, here)
            resolve_takes(spec.takes, here)
        msg = str(e.value)
        assert needle in msg and "\n" not in msg, (extra, msg)


def test_cli_bad_input_is_one_line(tmp_path, tiny_take, capsys):
    from mocap.cli import main

    p = write_experiment(tmp_path, tiny_take, {"a": {"set": {"energy.lambda_vvv": 1.0}}})
    assert main(["experiment", str(p), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "lambda_vvv" in err[0]
    assert main(["experiment", str(tmp_path / "missing.yaml")]) == 2
    assert "not found" in capsys.readouterr().err
    assert main(["experiment", str(p), "--workers", "0"]) == 2


def test_grid_expansion_and_configs(tmp_path, tiny_take):
    p = write_experiment(tmp_path, tiny_take, {
        "base": {}, "no_isa": {"set": {"sampler.enabled": False}},
        "one_cam": {"track": {"cameras": 1}, "label": "1 camera"},
    })
    spec, here = load_experiment(p)
    takes, variants, jobs = plan(spec, here, tmp_path / "out", log=lambda *_: None)
    assert [v.name for v in variants] == ["base", "no_isa", "one_cam"]
    assert len(jobs) == 3 and len({j.key for j in jobs}) == 3
    # the experiment's base is the project's default.yaml; shared and variant overrides on top
    assert variants[0].config.sampler.isa.iterations == 2 and variants[0].config.sampler.enabled
    assert variants[0].config.sampler.isa.spread_joint == 0.06  # default.yaml's, kept
    assert not variants[1].config.sampler.enabled
    assert variants[2].track.cameras == 1 and variants[2].label == "1 camera"
    # the same in TOML
    toml = tmp_path / "exp.toml"
    toml.write_text(f'''name = "t"
[takes]
folders = ["{tiny_take}"]
[track]
frames = [0, 3]
[variants.base]
[variants.no_isa]
set = {{"sampler.enabled" = false}}
''')
    spec_t, here_t = load_experiment(toml)
    vt = resolve_variants(spec_t, here_t)
    assert [v.name for v in vt] == ["base", "no_isa"] and not vt[1].config.sampler.enabled
    # the command line's --set reaches every variant of our tracker
    vs = resolve_variants(spec, here, ["refine.lambda_reg=5.0"])
    assert all(v.config.refine.lambda_reg == 5.0 for v in vs)
    # a null setting is written as the files spell it
    spec_n, here_n = load_experiment(write_experiment(tmp_path / "n", tiny_take, {"keep": {"set": {"refine_keep_ratio": None}}}))
    (vn,) = resolve_variants(spec_n, here_n)
    assert vn.config.refine_keep_ratio is None and "refine_keep_ratio=null" in vn.settings


# ----------------------------------------------------------------------------- running


@pytest.fixture(scope="module")
def first_run(tiny_take, tmp_path_factory):
    folder = tmp_path_factory.mktemp("exp")
    p = write_experiment(folder, tiny_take, {"isa": {}, "refine_only": {"set": {"sampler.enabled": False}}})
    res = run_file(p, folder / "out")
    return folder, p, res


def test_runs_write_tables_and_plots(first_run):
    folder, p, res = first_run
    out = folder / "out"
    assert len(res.ran) == 2 and not res.cached and not res.failed
    md = (out / "table.md").read_text()
    assert "isa" in md and "refine_only" in md and "frames: 0:3" in md and "sampler.enabled=false" in md
    with open(out / "table.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["variant"] for r in table] == ["isa", "refine_only"]
    for r in table:
        assert r["status"] == "done" and r["frames"] == "3"
        assert 0 <= float(r["mean_cm"]) <= float(r["max_cm"]) < 50
        assert float(r["s_per_frame"]) > 0 and r["lost_frames"] != ""
        assert r["frame_range"] == "0:3" and r["tier"] == "-"
        run = out / r["run"]
        assert (run / "run.json").is_file() and (run / "result" / "motion.npz").is_file()
        assert (run / "result" / "metrics.json").is_file()
    assert (out / f"marker_error_{Path(res.jobs[0].take_path).name}.png").stat().st_size > 1000
    assert (out / "mean_error.png").stat().st_size > 1000


def test_second_run_does_nothing_and_a_changed_variant_reruns_alone(first_run, tmp_path, monkeypatch):
    from mocap.track.tracker import Tracker

    folder, p, res = first_run
    out = folder / "out"
    calls = {"n": 0}
    real = Tracker.track_frame

    def counting(self, *a, **k):
        calls["n"] += 1
        return real(self, *a, **k)

    monkeypatch.setattr(Tracker, "track_frame", counting)
    again = run_file(p, out)
    assert not again.ran and len(again.cached) == 2 and calls["n"] == 0
    # change one variant: only it runs (here through the process pool, --workers 2)
    data = yaml.safe_load(p.read_text())
    data["variants"]["refine_only"]["set"]["refine.lambda_reg"] = 4.0
    p2 = folder / "exp2.yaml"
    p2.write_text(yaml.safe_dump(data))
    changed = run_file(p2, out, workers=2)
    assert len(changed.ran) == 1 and len(changed.cached) == 1 and not changed.failed
    assert changed.records[1]["variant"] == "refine_only" and changed.records[1]["key"] == changed.ran[0]
    with open(out / "table.csv") as f:
        assert [r["status"] for r in csv.DictReader(f)] == ["done", "done"]


def test_cli_run_of_a_finished_grid_only_reports(first_run, capsys):
    from mocap.cli import main

    folder, p, _ = first_run
    assert main(["experiment", str(p), "--out", str(folder / "out"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "2 runs: 0 ran, 2 cached, 0 failed" in out and "| refine_only |" in out


def test_report_only_shows_runs_of_another_code_version(first_run, monkeypatch, capsys):
    """After an edit of the sources every key changes; --report-only still tables the finished runs
    whose settings match (and says so), and runs nothing."""
    import mocap.experiment.methods as methods
    from mocap.cli import main
    from mocap.track.tracker import Tracker

    folder, p, _ = first_run
    monkeypatch.setattr(methods, "_CODE_HASHES", {})
    monkeypatch.setattr(methods, "code_version", lambda method, mode="source": "0123456789abcdef")
    monkeypatch.setattr("mocap.experiment.runner.code_version", methods.code_version)
    monkeypatch.setattr(Tracker, "track_frame", lambda *a, **k: pytest.fail("report-only must not track"))
    assert main(["experiment", str(p), "--out", str(folder / "out"), "--report-only"]) == 0
    assert "2 of 2 runs finished" in capsys.readouterr().out
    md = (folder / "out" / "table.md").read_text()
    assert "2 of 2 runs made by another code version" in md
    with open(folder / "out" / "table.csv") as f:
        assert [r["status"] for r in csv.DictReader(f)] == ["done", "done"]


def test_report_only_counts_a_run_made_before_a_setting_existed(first_run, tmp_path, monkeypatch, capsys):
    """A run whose stored config lacks a setting added since (here refine_keep_ratio) was made at
    that setting's default: --report-only still tables it for a variant at the default, and not for
    one that changes it."""
    import mocap.experiment.methods as methods
    from mocap.cli import main

    folder, p, _ = first_run
    out = tmp_path / "out"
    shutil.copytree(folder / "out", out)
    for jf in out.glob("runs/*/job.json"):  # as the code before the setting wrote them
        job = json.loads(jf.read_text())
        assert job["config"].pop("refine_keep_ratio") == 1.02
        jf.write_text(json.dumps(job))
    monkeypatch.setattr(methods, "_CODE_HASHES", {})
    monkeypatch.setattr(methods, "code_version", lambda method, mode="source": "0123456789abcdef")
    monkeypatch.setattr("mocap.experiment.runner.code_version", methods.code_version)
    assert main(["experiment", str(p), "--out", str(out), "--report-only"]) == 0
    assert "2 of 2 runs finished" in capsys.readouterr().out
    assert main(["experiment", str(p), "--out", str(out), "--report-only", "--set", "refine_keep_ratio=null"]) == 0
    assert "0 of 2 runs finished" in capsys.readouterr().out


def test_report_only_of_a_folder_without_runs_is_a_one_line_error(first_run, tmp_path, capsys):
    from mocap.cli import main

    _, p, _ = first_run
    assert main(["experiment", str(p), "--out", str(tmp_path / "nothing"), "--report-only"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no runs/ folder" in err[0]


def test_a_failing_run_is_reported_and_not_cached(tiny_take, tmp_path, capsys):
    from mocap.cli import main

    p = write_experiment(tmp_path, tiny_take, {"three_cams": {"track": {"cameras": 3}}})
    for _ in range(2):  # not cached: tried again
        assert main(["experiment", str(p), "--out", str(tmp_path / "out"), "--no-progress"]) == 1
        cap = capsys.readouterr()
        assert "0 cached, 1 failed" in cap.out
        assert "failed: tiny/three_cams: tiny: 3 cameras asked, the take has 2" in cap.err
    with open(tmp_path / "out" / "table.csv") as f:
        assert [r["status"] for r in csv.DictReader(f)] == ["failed"]


def test_interrupted_run_resumes_from_its_checkpoint(tiny_take, tmp_path, monkeypatch):
    from mocap.track.tracker import Tracker

    p = write_experiment(tmp_path, tiny_take, {"isa": {}}, frames=(0, 4))
    real = Tracker.track_frame
    calls = {"n": 0}

    def dying(self, *a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return real(self, *a, **k)

    monkeypatch.setattr(Tracker, "track_frame", dying)
    with pytest.raises(KeyboardInterrupt):
        run_file(p, tmp_path / "out")
    runs = list((tmp_path / "out" / "runs").iterdir())
    assert len(runs) == 1 and (runs[0] / "result" / "checkpoint.pt").is_file()
    assert not (runs[0] / "run.json").exists()
    calls["n"] = -100  # no more dying
    res = run_file(p, tmp_path / "out")
    assert res.ran == [runs[0].name] and res.records[0]["frames"] == 4
    assert calls["n"] == -100 + 1  # frames 1, 2 came from the checkpoint: only frame 3 was tracked


def test_ray_local_runs_one_tiny_case(tiny_take, tmp_path):
    ray = pytest.importorskip("ray")
    p = write_experiment(tmp_path, tiny_take, {"ray": {}}, frames=(0, 2))
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    try:
        res = run_file(p, tmp_path / "out", ray_address="local")
    finally:
        ray.shutdown()
    assert len(res.ran) == 1 and not res.failed and res.records[0]["frames"] == 2
    assert (tmp_path / "out" / "table.md").is_file()


def test_cli_runs_and_reports(tmp_path, tiny_take, capsys):
    from mocap.cli import main

    p = write_experiment(tmp_path, tiny_take, {"a": {}, "b": {"set": {"refine.lambda_reg": 1.0}}})
    assert main(["experiment", str(p), "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "1 takes x 2 variants = 2 runs" in text and "refine.lambda_reg=1.0" in text
    assert main(["experiment", str(p), "--dry-run", "--frames", "1:2"]) == 0
    assert "frames 1:2" in capsys.readouterr().out
    assert main(["experiment", str(p), "--dry-run", "--frames", "x"]) == 2
    assert "frames" in capsys.readouterr().err
    assert main(["experiment", str(p), "--dry-run", "--variants", "b"]) == 0
    assert "1 takes x 1 variants = 1 runs" in capsys.readouterr().out
    assert main(["experiment", str(p), "--dry-run", "--variants", "a,c"]) == 2
    assert "no variant 'c'" in capsys.readouterr().err
    shipped = ROOT / "experiments" / "ablations" / "isa.yaml"
    assert main(["experiment", str(shipped), "--dry-run", "--tier", "small", "--takes", "nosuch"]) == 2
    assert "'nosuch' is not in tier 'small'" in capsys.readouterr().err


# ----------------------------------------------------------------------------- shipped files


SHIPPED = sorted((ROOT / "experiments" / "ablations").glob("*.yaml")) + [
    ROOT / "experiments" / "comparison.yaml", ROOT / "experiments" / "tracker_dev.yaml"]


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_shipped_files_expand_to_valid_configs(path):
    from mocap.experiment.methods import available_methods
    from mocap.experiment.takes import resolve_takes

    spec, here = load_experiment(path)
    assert spec.note.strip(), f"{path.name} must say what it reproduces"
    assert spec.takes.suite and spec.takes.tier == "dev"
    methods = available_methods()  # ours and the baselines of mocap.baselines
    assert all(v.method in methods for v in spec.variants.values()), methods
    variants = resolve_variants(spec, here)
    assert len(variants) >= 2
    takes = resolve_takes(spec.takes, here)  # the tier's takes exist in the suite (not generated here)
    assert takes and all(t.synth is not None and t.synth.frames <= 100 for t in takes)
    for v in variants:
        json.dumps(v.config_dict())
    # what each variant changes really differs from the others
    dicts = [json.dumps([v.config_dict(), v.track.__dict__], sort_keys=True, default=str) for v in variants]
    assert len(set(dicts)) == len(dicts), path.name


def test_comparison_names_the_baselines():
    spec, _ = load_experiment(ROOT / "experiments" / "comparison.yaml")
    methods = {v.method for v in spec.variants.values()}
    assert {"ours", "posecut", "hasler"} <= methods



def test_suite_takes_are_generated_once_into_the_cache(tiny_take, tmp_path, monkeypatch):
    """A suite tier's takes are made on demand (here the renderer is replaced by a copy of the
    tiny take: mocap.synth's own tests render), atomically, and reused by the next plan."""
    import mocap.synth.take as synth_take

    made = []

    def fake_synthesize(cfg, out, progress=False, force=False):
        made.append((cfg.name, cfg.frames, cfg.width))
        shutil.copytree(tiny_take, out)
        return {}

    monkeypatch.setattr(synth_take, "synthesize", fake_synthesize)
    suite = tmp_path / "suite.yaml"
    suite.write_text(yaml.safe_dump({
        "defaults": {"fps": 60, "width": 960, "height": 540, "cameras": 2},
        "takes": {"a": {"motion": "builtin", "seed": 1, "frames": 50}, "b": {"motion": "builtin", "seed": 2, "frames": 50}},
        "tiers": {"tiny": {"takes": ["a", "b"], "width": 320, "height": 180, "max_frames": 6}},
    }))
    exp = tmp_path / "exp.yaml"
    exp.write_text(yaml.safe_dump({
        "takes": {"suite": "suite.yaml", "tier": "tiny", "names": ["b"], "cache": "cache"},
        "variants": {"x": {}, "y": {"set": {"refine.lambda_reg": 1.0}}},
    }))
    spec, here = load_experiment(exp)
    (tmp_path / "cache").mkdir()
    takes, _, _ = plan(spec, here, tmp_path / "out", generate=False)
    (takes[0].path.with_name(takes[0].path.name + ".partial")).mkdir()  # an interrupted generation
    takes, variants, jobs = plan(spec, here, tmp_path / "out", log=lambda *_: None)
    assert made == [("b", 6, 320)] and [t.name for t in takes] == ["b"]
    assert takes[0].path.parent == tmp_path / "cache" and (takes[0].path / "synth.json").is_file()
    assert not takes[0].path.with_name(takes[0].path.name + ".partial").exists()
    assert len(jobs) == 2
    _, _, again = plan(spec, here, tmp_path / "out", log=lambda *_: None)
    assert len(made) == 1 and [j.key for j in again] == [j.key for j in jobs]
    from mocap.experiment.schema import describe_spec

    assert describe_spec(spec)["tier"] == "tiny"
    with pytest.raises(ConfigError, match="'zz' is not in tier"):
        spec2, _ = load_experiment(exp)
        spec2.takes.names = ["zz"]
        plan(spec2, here, tmp_path / "out", generate=False)
