"""Running the grid: one job per (take, variant), cached by a hash of what decides its result.

``OUT/runs/<key>/`` holds a run: ``job.json`` (what it is), ``result/`` (the tracker's result
folder, with its checkpoint while it runs) and ``run.json`` (written atomically when the run and
its evaluation are finished). The key hashes the take's fingerprint, the method, its resolved
config, the track options and the code version, so a re-run of the file does only the runs that
are missing or changed, and a half-finished run resumes from its checkpoint. A crash or Ctrl-C
loses no finished run.

Jobs run in this process (``workers=1``), in a pool of processes (``workers=N``) or as Ray tasks
(``ray_address``: ``"local"`` starts a local instance, anything else is passed to ``ray.init``;
the output folder must then be on a file system the Ray workers share).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

from mocap.errors import InputError, MocapError
from mocap.experiment.methods import code_version, get_method
from mocap.experiment.schema import ExperimentSpec, Variant, frame_range, resolve_variants
from mocap.experiment.takes import TakeRef, camera_names, ensure_take, fingerprint, resolve_takes


@dataclass
class Job:
    """One (take, variant) run; plain data, so it pickles to processes and Ray workers."""

    key: str
    take: str
    take_path: str
    variant: str
    label: str
    method: str
    config: dict
    track: dict
    run_dir: str
    lost_cm: float = 10.0
    threads: int = 0  # torch threads in a worker (0: leave as is)

    @property
    def run_json(self) -> Path:
        return Path(self.run_dir) / "run.json"


@dataclass
class ExperimentResult:
    """What :func:`run_experiment` did."""

    spec: ExperimentSpec
    out: Path
    jobs: list[Job]
    records: list[dict]
    ran: list[str] = field(default_factory=list)  # keys run now
    cached: list[str] = field(default_factory=list)  # keys reused
    failed: list[dict] = field(default_factory=list)
    files: dict[str, Path] = field(default_factory=dict)


def run_key(take_id: str, variant: Variant, code: str) -> str:
    payload = {
        "take": take_id, "method": variant.method, "config": variant.config_dict(),
        "track": asdict(variant.track), "code": code,
    }
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def plan(spec: ExperimentSpec, here: Path | None, out: Path, extra_set: list[str] = (),
         progress: bool = False, generate: bool = True, log=print) -> tuple[list[TakeRef], list[Variant], list[Job]]:
    """Expand the grid; generate missing suite takes (``generate``) and build the jobs."""
    variants = resolve_variants(spec, here, extra_set)
    takes = resolve_takes(spec.takes, here)
    jobs: list[Job] = []
    if not generate:
        return takes, variants, jobs
    for ref in takes:
        if ref.synth is not None and not (ref.path / "synth.json").is_file():
            log(f"generating take '{ref.name}' ({ref.source}) into {ref.path}")
        ensure_take(ref, progress=progress)
    for ref in takes:
        take_id = fingerprint(ref.path)
        for v in variants:
            key = run_key(take_id, v, code_version(get_method(v.method), spec.code_version))
            jobs.append(Job(key=key, take=ref.name, take_path=str(ref.path), variant=v.name, label=v.label,
                            method=v.method, config=v.config_dict(), track=asdict(v.track),
                            run_dir=str(out / "runs" / key), lost_cm=spec.metrics.lost_cm))
    return takes, variants, jobs


def load_record(job: Job) -> dict | None:
    """The finished record of a job, if its run.json exists and is complete."""
    try:
        rec = json.loads(job.run_json.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return rec if rec.get("status") == "done" and rec.get("key") == job.key else None


def _metrics(result: Path, take: Path, lost_cm: float) -> dict | None:
    from mocap.evaluate import evaluate

    if not (take / "gt").is_dir():
        return None
    m = evaluate(result, take, lost_cm=lost_cm, plot=False)
    me = m["marker_error_cm"]
    return {
        "marker_mean_cm": me["mean"], "marker_median_cm": me["median"], "marker_max_cm": me["max"],
        "per_frame_cm": me["per_frame"], "frame_index": m["frame_index"],
        "mpjpe_cm": m["mpjpe_cm"]["mean"], "lost_frames": m["lost_frames"],
        "lost_cm": m["lost_threshold_cm"], "frames": m["frames"],
    }


def execute(job: Job, progress: bool = False) -> dict:
    """Run one job (resuming its checkpoint), evaluate it, write run.json; returns the record.

    An error of this run (bad input, or a crash) becomes a record with status "failed" (the
    traceback in ``error.txt``), so the other runs go on; Ctrl-C passes.
    """
    from mocap.config import from_dict
    from mocap.track.run import TrackRequest

    if job.threads:
        import torch

        torch.set_num_threads(job.threads)
    run_dir = Path(job.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_json(run_dir / "job.json", asdict(job))
    rec = {"key": job.key, "take": job.take, "variant": job.variant, "label": job.label, "method": job.method}
    t0 = time.perf_counter()
    try:
        method = get_method(job.method)
        cfg = from_dict(method.config_cls, job.config)
        take = Path(job.take_path)
        tr = job.track
        a, b = frame_range(tr["frames"])
        req = TrackRequest(
            take=take, out=run_dir / "result", cameras=camera_names(take, tr["cameras"]), frames=(a, b),
            init=tr["init"], shape="default" if tr["shape"] in ("default", False) else "init",
            resume=True, overlays=bool(tr["overlays"]), progress=progress,
        )
        summary = method.run(req, cfg)
        wall = time.perf_counter() - t0
        metrics = _metrics(req.out, take, job.lost_cm)
    except Exception as e:  # this run failed: the others go on; the next invocation tries it again
        first = str(e).splitlines()[0] if str(e) else ""
        rec.update(status="failed", error=first if isinstance(e, MocapError) else f"{type(e).__name__}: {first}")
        (run_dir / "error.txt").write_text(traceback.format_exc(), encoding="utf-8")
        return rec
    rec.update(
        status="done", frames=int(summary.get("frames", 0)),
        seconds_per_frame=float(summary.get("seconds_per_frame", 0.0)), wall_s=round(wall, 2),
        lost_tracker=list(summary.get("lost", [])), metrics=metrics, result=str(req.out),
        cameras=req.cameras, finished=time.strftime("%Y-%m-%dT%H:%M:%S"),
    )
    _write_json(job.run_json, rec)
    (run_dir / "error.txt").unlink(missing_ok=True)
    return rec


def _refresh_metrics(job: Job, rec: dict) -> dict:
    """A cached record scored with another lost threshold is re-evaluated (cheap, no tracking)."""
    m = rec.get("metrics")
    if m is not None and m.get("lost_cm") != job.lost_cm:
        rec["metrics"] = _metrics(Path(rec["result"]), Path(job.take_path), job.lost_cm)
        _write_json(job.run_json, rec)
    return rec


# ----------------------------------------------------------------------------- executors


def _init_worker(threads: int) -> None:
    import torch

    torch.set_num_threads(max(1, threads))


def _run_serial(jobs, bar, on_done) -> None:
    for job in jobs:
        bar.set_postfix_str(f"{job.take}/{job.variant}")
        on_done(job, execute(job, progress=not bar.disable))


def _run_pool(jobs, workers, bar, on_done) -> None:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    threads = max(1, (os.cpu_count() or 1) // workers)
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("spawn"),
                             initializer=_init_worker, initargs=(threads,)) as pool:
        futures = {pool.submit(execute, job): job for job in jobs}
        try:
            for fut in as_completed(futures):
                on_done(futures[fut], fut.result())
        except BaseException:
            for f in futures:
                f.cancel()
            raise


def _run_ray(jobs, address, workers, bar, on_done) -> None:
    try:
        import ray
    except ImportError:
        raise InputError("--ray needs the ray package (pip install 'mocap[ray]')") from None
    started = False
    if not ray.is_initialized():
        if address == "local":
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        task = ray.remote(num_cpus=1)(execute)
        for job in jobs:
            job.threads = job.threads or 1
        refs = {task.remote(job): job for job in jobs}
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for r in done:
                on_done(refs[r], ray.get(r))
    except BaseException:
        for r in refs if "refs" in locals() else []:
            ray.cancel(r, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def run_experiment(spec: ExperimentSpec, here: Path | None, out: str | os.PathLike, workers: int = 1,
                   ray_address: str | None = None, extra_set: list[str] = (), progress: bool = True,
                   log=print) -> ExperimentResult:
    """Run what is missing of the grid, then write the tables and plots under ``out``."""
    from tqdm import tqdm

    from mocap.experiment.report import write_report

    if workers < 1:
        raise InputError(f"--workers must be at least 1, got {workers}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    takes, variants, jobs = plan(spec, here, out, extra_set, progress=progress, log=log)
    result = ExperimentResult(spec, out, jobs, [])
    records: dict[str, dict] = {}
    todo = []
    for job in jobs:
        rec = load_record(job)
        if rec is not None:
            records[job.key] = _refresh_metrics(job, rec)
            result.cached.append(job.key)
        else:
            todo.append(job)
    seen = set()
    unique = [j for j in todo if not (j.key in seen or seen.add(j.key))]  # identical variants run once
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), desc=f"experiment {spec.name}", unit="run",
               disable=not progress, dynamic_ncols=True)

    def on_done(job: Job, rec: dict) -> None:
        records[job.key] = rec
        result.ran.append(job.key)
        bar.update(sum(1 for j in todo if j.key == job.key))
        if rec.get("status") != "done":
            bar.write(f"run {job.take}/{job.variant} failed: {rec.get('error')}")

    try:
        if unique:
            if ray_address:
                _run_ray(unique, ray_address, workers, bar, on_done)
            elif workers > 1:
                _run_pool(unique, workers, bar, on_done)
            else:
                _run_serial(unique, bar, on_done)
    finally:
        bar.close()
        result.records = [records[j.key] for j in jobs if j.key in records]
        result.failed = [r for r in result.records if r.get("status") != "done"]
        result.files = write_report(spec, variants, takes, jobs, records, out)
    return result


def _normalized_config(method: str, config: dict) -> str:
    """A run's config as canonical JSON, with the settings its code version lacked at their defaults.

    A setting added after a run was made (its dict lacks the key) took its default then, since a new
    setting's default keeps the old behaviour; so the run still matches a variant that leaves it at
    the default. An unknown method or a config this version cannot read is compared as stored.
    """
    from mocap.config import from_dict, to_dict

    try:
        config = to_dict(from_dict(get_method(method).config_cls, config))
    except Exception:  # another version's keys: keep it as it is (it then matches nothing new)
        pass
    return json.dumps(config, sort_keys=True, default=str)


def report_only(spec: ExperimentSpec, here: Path | None, out: str | os.PathLike, extra_set: list[str] = (),
                log=print) -> ExperimentResult:
    """Write the tables and plots from the finished runs under ``out``, running nothing.

    A run made by another code version (its key differs) still counts when its take, method,
    config and track options are the variant's; the table's header says how many such runs it
    shows. Finished long sweeps stay reportable after an unrelated edit of the sources.
    """
    from dataclasses import replace

    from mocap.experiment.report import write_report

    out = Path(out)
    if not (out / "runs").is_dir():
        raise InputError(f"--report-only: {out} holds no runs/ folder: nothing to report")
    takes, _, _ = plan(spec, here, out, extra_set, generate=False)
    missing = [t.name for t in takes if t.synth is not None and not (t.path / "synth.json").is_file()]
    if missing:
        raise InputError(f"take '{missing[0]}' was never generated: nothing of it to report")
    takes, variants, jobs = plan(spec, here, out, extra_set, log=log)
    found: dict[tuple, tuple[float, Path]] = {}
    for jf in out.glob("runs/*/job.json"):
        try:
            j = json.loads(jf.read_text(encoding="utf-8"))
            rec = json.loads((jf.parent / "run.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if rec.get("status") != "done":
            continue
        what = (j["take"], j["method"], _normalized_config(j["method"], j["config"]),
                json.dumps(j["track"], sort_keys=True, default=str))
        mtime = (jf.parent / "run.json").stat().st_mtime
        if what not in found or mtime > found[what][0]:
            found[what] = (mtime, jf.parent)
    records: dict[str, dict] = {}
    shown, other = [], 0
    for job in jobs:
        rec = load_record(job)
        if rec is None:
            what = (job.take, job.method, _normalized_config(job.method, job.config),
                    json.dumps(job.track, sort_keys=True, default=str))
            if what in found:
                run_dir = found[what][1]
                job = replace(job, key=run_dir.name, run_dir=str(run_dir))
                rec = load_record(job)
                other += rec is not None
        if rec is not None:
            records[job.key] = rec
        shown.append(job)
    result = ExperimentResult(spec, out, shown, [records[j.key] for j in shown if j.key in records])
    result.cached = list(records)
    result.files = write_report(spec, variants, takes, shown, records, out,
                                code_note=f"{other} of {len(shown)} runs made by another code version" if other else "")
    return result

