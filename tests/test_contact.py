"""The foot-contact term: anchors from a pose history (against a plain loop), the term's shape,
errors, gradient, and that it pins a planted foot but not a swinging one."""

import pytest
import torch

from mocap.energy.contact import contact_anchors, contact_term
from mocap.errors import InputError

STAND, MARGIN, SPEED = 0.08, 0.03, 0.02


def _reference(ankles, stand, margin, speed):
    """Plain loops: walk back from the last frame while the foot is in contact."""
    T = ankles.shape[0]
    anchors, active = torch.zeros(2, 2, dtype=ankles.dtype), torch.zeros(2, dtype=torch.bool)
    for j in range(2):
        def on(t):
            return t > 0 and ankles[t, j, 2] <= stand + margin and (ankles[t, j, :2] - ankles[t - 1, j, :2]).norm() <= speed

        anchors[j] = ankles[T - 1, j, :2]
        active[j] = on(T - 1) if T >= 2 else False
        t = T - 1
        while t >= 0 and on(t):
            anchors[j] = ankles[t, j, :2]
            t -= 1
    return anchors, active


def _walk(T=12, seed=0):
    """Left foot planted for the last 6 frames, right foot swinging (high and fast)."""
    g = torch.Generator().manual_seed(seed)
    a = torch.zeros(T, 2, 3, dtype=torch.float64)
    a[:, 0, 0] = torch.cat([torch.linspace(-0.3, 0.0, T - 6), torch.zeros(6)])
    a[:, 0, 2] = torch.cat([torch.full((T - 6,), 0.2), torch.full((6,), STAND)])
    a[:, 0, :2] += 0.003 * torch.randn(T, 2, generator=g, dtype=torch.float64)  # tracking noise
    a[:, 1, 0] = torch.linspace(-0.5, 0.5, T)
    a[:, 1, 2] = 0.15
    return a


def test_shapes():
    anchors, active = contact_anchors(_walk(), STAND, MARGIN, SPEED)
    assert anchors.shape == (2, 2) and active.shape == (2,) and active.dtype == torch.bool
    e = contact_term(torch.randn(5, 2, 3, dtype=torch.float64), anchors, active, 0.01)
    assert e.shape == (5,)


def test_errors():
    with pytest.raises(InputError, match="ankles"):
        contact_anchors(torch.zeros(4, 3, 3), STAND, MARGIN, SPEED)
    with pytest.raises(InputError, match="ankles"):
        contact_term(torch.zeros(4, 17, 3), torch.zeros(2, 2), torch.ones(2, dtype=torch.bool), 0.01)
    with pytest.raises(InputError, match="scale"):
        contact_term(torch.zeros(4, 2, 3), torch.zeros(2, 2), torch.ones(2, dtype=torch.bool), 0.0)


@pytest.mark.parametrize("T", [1, 2, 5, 12])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_anchors_match_loop(T, seed):
    a = _walk(12, seed)[-T:]
    got = contact_anchors(a, STAND, MARGIN, SPEED)
    want = _reference(a, STAND, MARGIN, SPEED)
    assert torch.equal(got[1], want[1])
    assert torch.allclose(got[0][want[1]], want[0][want[1]])


def test_planted_foot_anchored_where_it_landed():
    a = _walk()
    anchors, active = contact_anchors(a, STAND, MARGIN, SPEED)
    assert active.tolist() == [True, False]  # planted left, swinging right
    # the anchor is the first planted frame (index 6), not the last: no creeping
    assert torch.allclose(anchors[0], a[6, 0, :2])


def test_term_pins_only_active_feet():
    a = _walk()
    anchors, active = contact_anchors(a, STAND, MARGIN, SPEED)
    here = a[-1:].clone()
    slid = here.clone()
    slid[0, 0, 0] += 0.05  # planted foot slides 5 cm
    swung = here.clone()
    swung[0, 1, 0] += 0.05  # swinging foot moves 5 cm
    e = contact_term(torch.cat([here, slid, swung]), anchors, active, 0.01)
    assert e[1] > e[0] + 1.0
    assert torch.isclose(e[2], e[0])
    none = contact_term(torch.cat([here, slid]), anchors, torch.zeros(2, dtype=torch.bool), 0.01)
    assert torch.equal(none, torch.zeros(2, dtype=torch.float64))


def test_gradcheck():
    a = _walk()
    anchors, active = contact_anchors(a, STAND, MARGIN, SPEED)
    x = (a[-2:] + 0.01).clone().requires_grad_(True)
    assert torch.autograd.gradcheck(lambda y: contact_term(y, anchors, active, 0.01), (x,))
