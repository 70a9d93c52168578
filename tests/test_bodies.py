"""SDF primitives: sign, zero level set, unit and finite gradients (special points included), exact
distances against brute-force nearest points on densely sampled surfaces, jit, hashability."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from matplotlib.path import Path

from jaxgran.core.errors import ParameterError
from jaxgran.geometry.shapes import Blade, Cylinder, Ellipse, Polygon


@functools.cache
def _evaluator(sdf, dim):
    return jax.jit(jax.vmap(jax.value_and_grad(lambda *p: sdf(p), argnums=tuple(range(dim)))))


def _eval(sdf, pts):
    """Values and gradients (n, dim) of ``sdf`` at points ``pts`` (n, dim), jitted (padded to a
    multiple of 4096 points: one compilation per body)."""
    n, dim = pts.shape
    padded = np.concatenate([pts, np.repeat(pts[:1], -n % 4096, axis=0)])
    d, g = _evaluator(sdf, dim)(*(jnp.asarray(padded[:, i]) for i in range(dim)))
    return np.asarray(d)[:n], np.stack([np.asarray(gi)[:n] for gi in g], axis=-1)


def _brute(pts, surface, chunk=64):
    """Distance [m] from each point to the nearest of the ``surface`` samples (found through a
    matrix product, then measured exactly)."""
    k = np.concatenate(
        [
            np.argmin(np.sum(surface**2, axis=1) - 2 * pts[i : i + chunk] @ surface.T, axis=1)
            for i in range(0, len(pts), chunk)
        ]
    )
    return np.linalg.norm(pts - surface[k], axis=1)


def _grid(lower, upper, n):
    """Nodes (n^dim, dim) of a regular grid over the box from ``lower`` to ``upper`` [m]."""
    axes = np.meshgrid(*(np.linspace(lo, hi, n) for lo, hi in zip(lower, upper)), indexing="ij")
    return np.stack([c.ravel() for c in axes], axis=1)


def _check_gradients(sdf, pts, special):
    """|grad| = 1 and finite at ``pts`` and at the ``special`` points (corners, axes, centres, a
    grid); grad matches central differences of the value at ``pts`` (off the medial axis)."""
    n, dim = pts.shape
    h = 1e-6
    steps = h * np.concatenate([np.eye(dim), -np.eye(dim)])
    d, g = _eval(sdf, np.concatenate([pts, special, *(pts + step for step in steps)]))
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(np.linalg.norm(g, axis=-1), 1.0, atol=1e-12)
    shifted = d[n + len(special) :].reshape(2, dim, n)
    np.testing.assert_allclose(g[:n], ((shifted[0] - shifted[1]) / (2 * h)).T, atol=1e-6)


# --- Ellipse ---------------------------------------------------------------------------------------

ELLIPSE = Ellipse((0.3, -0.1), (2.0, 0.5), 25.0)


def _ellipse_frame(e, pts):
    c, s = math.cos(math.radians(e.angle_deg)), math.sin(math.radians(e.angle_deg))
    dx, dy = pts[:, 0] - e.center[0], pts[:, 1] - e.center[1]
    return c * dx + s * dy, c * dy - s * dx


def _ellipse_reference(e, pts, m=6000):
    """Signed distance by brute force: the two best local minima over m parametric samples, each
    refined five times by a 50 times finer local sampling."""
    a, b = e.semi_axes
    u, v = _ellipse_frame(e, pts)
    th = np.linspace(0.0, 2 * np.pi, m, endpoint=False)
    d2 = (u[:, None] - a * np.cos(th)) ** 2 + (v[:, None] - b * np.sin(th)) ** 2
    local = (d2 <= np.roll(d2, 1, axis=1)) & (d2 <= np.roll(d2, -1, axis=1))
    best = th[np.argpartition(np.where(local, d2, np.inf), 1, axis=1)[:, :2]]  # (n, 2)
    h = 2 * np.pi / m
    for _ in range(5):
        loc = best[..., None] + np.linspace(-2 * h, 2 * h, 201)
        d2 = (u[:, None, None] - a * np.cos(loc)) ** 2 + (v[:, None, None] - b * np.sin(loc)) ** 2
        best = np.take_along_axis(loc, np.argmin(d2, axis=-1)[..., None], axis=-1)[..., 0]
        h /= 50
    d = np.sqrt(np.min((u[:, None] - a * np.cos(best)) ** 2 + (v[:, None] - b * np.sin(best)) ** 2, axis=1))
    return np.where((u / a) ** 2 + (v / b) ** 2 < 1, -d, d)


def _ellipse_points(e, n=1200, seed=0):
    """Random points about ``e`` (world frame): a third near its focal segment, a sixth clustered at
    the cusps of its evolute (where the iteration converges slowest)."""
    rng = np.random.default_rng(seed)
    a, b = e.semi_axes
    uv = rng.uniform(-1.6, 1.6, (n, 2)) * (a, b)
    k, m = n // 3, n // 6
    focal = rng.uniform(-1.05, 1.05, k) * abs(a * a - b * b) / max(a, b)
    uv[:k] = np.stack([focal, 0.05 * min(a, b) * rng.uniform(-1, 1, k)], axis=1)
    cusps = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]) * (a * a - b * b) / (a, -b)
    spread = 0.02 * min(a, b) * rng.uniform(0, 1, (m, 1)) ** 3
    uv[k : k + m] = cusps[rng.integers(0, 4, m)] + spread * rng.normal(0, 1, (m, 2))
    if b > a:
        uv[:k] = uv[:k, ::-1]
    c, s = math.cos(math.radians(e.angle_deg)), math.sin(math.radians(e.angle_deg))
    return np.stack([c * uv[:, 0] - s * uv[:, 1], s * uv[:, 0] + c * uv[:, 1]], axis=1) + e.center


@pytest.mark.parametrize(
    "semi_axes, angle, tol",
    [
        ((1.0, 1.0), 0.0, 1e-12),
        ((2.0, 0.5), 25.0, 1e-9),
        ((0.01, 0.03), -70.0, 1e-9),
        ((30.0, 1.0), 10.0, 3e-9),
        ((100.0, 1.0), 0.0, 1e-8),
    ],
)
def test_ellipse_against_brute_force(semi_axes, angle, tol):
    """Max |error| / min(semi_axes) below the documented accuracy; a lower bound of the distance."""
    e = Ellipse((0.3, -0.1), semi_axes, angle)
    pts = _ellipse_points(e)
    ref = _ellipse_reference(e, pts)
    d, _ = _eval(e, pts)
    scale = min(semi_axes)
    assert np.max(np.abs(d - ref)) < tol * scale
    assert np.all(d <= ref + 1e-12 * max(semi_axes))  # round-off of the coordinates
    assert np.all(np.sign(d[np.abs(ref) > 1e-9 * scale]) == np.sign(ref[np.abs(ref) > 1e-9 * scale]))


def test_ellipse_surface_sign_and_gradients():
    e = ELLIPSE
    a, b = e.semi_axes
    c, s = math.cos(math.radians(e.angle_deg)), math.sin(math.radians(e.angle_deg))

    def world(u, v):
        return np.stack([c * u - s * v, s * u + c * v], axis=-1) + e.center

    th = np.linspace(0.0, 2 * np.pi, 97)
    assert np.max(np.abs(_eval(e, world(a * np.cos(th), b * np.sin(th)))[0])) < 1e-10 * b
    d, _ = _eval(e, world(np.array([0.0, 0.95 * a, 1.1 * a, 0.0]), np.array([0.0, 0.0, 0.0, -1.2 * b])))
    np.testing.assert_allclose(d, [-b, -0.05 * a, 0.1 * a, 0.2 * b], atol=1e-12)
    focus, cusp = math.sqrt(a * a - b * b), (a * a - b * b) / a
    special = world(
        np.array([0.0, focus, -focus, cusp, -cusp, a, -a, 0.0, 0.0, 0.5, 0.0]),
        np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, b, -b, 0.0, (b * b - a * a) / b]),
    )
    special = np.concatenate([special, _grid((-2.0, -1.5), (2.5, 1.5), 25)])
    _check_gradients(e, _ellipse_points(e, 300, seed=1)[150:], special)  # not at the evolute's cusps
    d, g = _eval(Ellipse((0.3, -0.1), (1.0, 1.0)), np.array([[0.3, -0.1]]))  # a circle's centre
    assert abs(d[0] + 1.0) < 1e-15 and abs(np.linalg.norm(g) - 1.0) < 1e-12


# --- Polygon ---------------------------------------------------------------------------------------

STAR = tuple(
    (r * math.cos(math.pi / 2 + k * math.pi / 5), r * math.sin(math.pi / 2 + k * math.pi / 5))
    for k, r in zip(range(10), [1.0, 0.4] * 5)
)
L_SHAPE_CW = ((0.0, 0.0), (0.0, 2.0), (1.0, 2.0), (1.0, 1.0), (2.0, 1.0), (2.0, 0.0))  # clockwise
TRIANGLE = ((0.0, 0.0), (3.0, 0.0), (0.5, 1.0))


def _polygon_boundary(vertices, h):
    v = np.asarray(vertices)
    w = np.roll(v, -1, axis=0)
    parts = []
    for p, q in zip(v, w):
        t = np.linspace(0.0, 1.0, int(np.ceil(np.linalg.norm(q - p) / h)) + 1)[:, None]
        parts.append(p + t * (q - p))
    return np.concatenate(parts)


@pytest.mark.parametrize("vertices", [STAR, L_SHAPE_CW, TRIANGLE])
def test_polygon_against_brute_force(vertices):
    poly = Polygon(vertices)
    v = np.asarray(vertices)
    lo, hi = v.min(axis=0) - 0.5, v.max(axis=0) + 0.5
    pts = np.random.default_rng(2).uniform(lo, hi, (800, 2))
    h = 4e-4
    surface = _polygon_boundary(vertices, h)
    d, _ = _eval(poly, pts)
    gap = _brute(pts, surface) - np.abs(d)
    assert np.all(gap > -1e-12) and np.all(gap < h / 2 + 1e-12)
    inside = Path(v).contains_points(pts)
    far = np.abs(d) > h
    np.testing.assert_array_equal(d[far] < 0, inside[far])
    assert np.max(np.abs(_eval(poly, surface[::7])[0])) < 1e-12  # zero level set
    mid = 0.5 * (v + np.roll(v, -1, axis=0))
    special = np.concatenate([v, mid, v.mean(axis=0, keepdims=True), [[0.0, 0.0]], _grid(lo, hi, 25)])
    _check_gradients(poly, pts[:200], special)


def test_polygon_orientation_and_known_values():
    ccw = Polygon(L_SHAPE_CW[::-1])
    cw = Polygon(L_SHAPE_CW)
    pts = np.array([[0.5, 0.5], [0.8, 0.8], [1.2, 1.1], [0.5, 3.0], [-1.0, -1.0], [1.0, 1.0]])
    expect = [-0.5, -math.sqrt(0.08), 0.1, 1.0, math.sqrt(2.0), 0.0]
    for poly in (ccw, cw):
        d, g = _eval(poly, pts)
        np.testing.assert_allclose(d, expect, atol=1e-12)
    np.testing.assert_allclose(g[0], [-1.0, 0.0], atol=1e-12)  # nearest edges x = 0, y = 0: the first
    np.testing.assert_allclose(g[1], [math.sqrt(0.5)] * 2, atol=1e-12)  # to the reflex vertex (1, 1)


# --- Cylinder --------------------------------------------------------------------------------------

CYLINDER = Cylinder((0.1, -0.2, 0.3), 0.5, 0.8, axis=1)


def _cylinder_surface(c, h):
    """Samples (n, 3) on a Cylinder's side and caps, spacing about ``h`` [m]."""
    r, half = c.radius, c.half_length
    th = np.linspace(0.0, 2 * np.pi, int(2 * np.pi * r / h), endpoint=False)
    z = np.linspace(-half, half, int(2 * half / h) + 1)
    rr = np.linspace(0.0, r, int(r / h) + 1)
    side = np.stack(np.broadcast_arrays(r * np.cos(th)[:, None], r * np.sin(th)[:, None], z), -1)
    caps = [
        np.stack(np.broadcast_arrays(rr[:, None] * np.cos(th), rr[:, None] * np.sin(th), zc), -1)
        for zc in (-half, half)
    ]
    local = np.concatenate([p.reshape(-1, 3) for p in [side, *caps]])
    a, b = (c.axis + 1) % 3, (c.axis + 2) % 3
    out = np.empty_like(local)
    out[:, a], out[:, b], out[:, c.axis] = local[:, 0], local[:, 1], local[:, 2]
    return out + c.center


def test_cylinder_against_brute_force():
    cyl = CYLINDER
    h = 6e-3
    surface = _cylinder_surface(cyl, h)
    pts = cyl.center + np.random.default_rng(3).uniform(-1.2, 1.2, (300, 3))
    d, _ = _eval(cyl, pts)
    gap = _brute(pts, surface) - np.abs(d)
    assert np.all(gap > -1e-12) and np.all(gap < h)
    u, v, z = (pts - cyl.center).T[[2, 0, 1]]  # across, across, along axis 1
    inside = (u**2 + v**2 < cyl.radius**2) & (np.abs(z) < cyl.half_length)
    far = np.abs(d) > 1e-9
    np.testing.assert_array_equal(d[far] < 0, inside[far])
    assert np.max(np.abs(_eval(cyl, surface[::50])[0])) < 1e-12
    on_axis = [[0, 0, 0], [0, 0.8, 0], [0, -0.8, 0], [0, 0.5, 0], [0, 1.5, 0], [0, 0.3, 0]]
    rims_cone_corner = [[0, 0.8, 0.5], [0.5, -0.8, 0], [0, 0.3, 0.5], [0, 0.5, 0.2], [0, 2.0, 1.0]]
    special = cyl.center + np.concatenate([on_axis, rims_cone_corner, _grid([-1.0] * 3, [1.0] * 3, 12)])
    _check_gradients(cyl, pts[:150], special)
    d, g = _eval(cyl, special[:2])
    np.testing.assert_allclose(d, [-0.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(g, [[0, 0, 1], [0, 1, 0]], atol=1e-12)  # fallback +e_a; cap normal


# --- Blade -----------------------------------------------------------------------------------------

BLADE = Blade(
    (0.1, -0.2, 0.3), 0.05, 0.02, 0.005, azimuth_deg=40.0, rake_deg=30.0, bevel_deg=40.0, root=0.01, axis=2
)


def _blade_frame(bl):
    """Unit vectors e_r, e_t, e_axis (rows) of a Blade."""
    a, b = (bl.axis + 1) % 3, (bl.axis + 2) % 3
    c, s = math.cos(math.radians(bl.azimuth_deg)), math.sin(math.radians(bl.azimuth_deg))
    e = np.zeros((3, 3))
    e[0, a], e[0, b], e[1, a], e[1, b], e[2, bl.axis] = c, s, -s, c, 1.0
    return e


def _blade_plate_coords(bl, pts):
    """(s, normal, height) plate coordinates [m]: the geometry as the docstring states it."""
    er, et, ez = _blade_frame(bl)
    rel = pts - bl.center
    c, s = math.cos(math.radians(bl.rake_deg)), math.sin(math.radians(bl.rake_deg))
    normal, height = c * et + s * ez, -s * et + c * ez
    return rel @ er, rel @ normal, rel @ height


def _blade_inside(bl, pts):
    r, n, z = _blade_plate_coords(bl, pts)
    w, h = bl.half_thickness, bl.half_height
    slope = math.tan(math.radians(bl.bevel_deg))  # bevel: height above the bottom >= (n + w) / tan
    return (
        (r > bl.root)
        & (r < bl.root + 2 * bl.half_length)
        & (np.abs(n) < w)
        & (np.abs(z) < h)
        & (z + h > (n + w) / slope)
    )


def _blade_surface(bl, h):
    """Samples (n, 3) on a Blade's faces, spacing about ``h`` [m], from its section polygon."""
    er, et, ez = _blade_frame(bl)
    section = _polygon_boundary(bl.section().vertices, h)
    s = np.linspace(bl.root, bl.root + 2 * bl.half_length, int(2 * bl.half_length / h) + 1)
    side = s[:, None, None] * er + section[None, :, :1] * et + section[None, :, 1:] * ez
    w, hh = bl.half_thickness, bl.half_height
    grid = np.stack(
        np.meshgrid(np.linspace(-w, w, int(2 * w / h) + 1), np.linspace(-hh, hh, int(2 * hh / h) + 1)), -1
    ).reshape(-1, 2)
    c, sn = math.cos(math.radians(bl.rake_deg)), math.sin(math.radians(bl.rake_deg))
    tz = np.stack([c * grid[:, 0] - sn * grid[:, 1], sn * grid[:, 0] + c * grid[:, 1]], -1)
    tz = tz[Path(np.asarray(bl.section().vertices)).contains_points(tz)]
    caps = [r * er + tz[:, :1] * et + tz[:, 1:] * ez for r in (bl.root, bl.root + 2 * bl.half_length)]
    return np.concatenate([side.reshape(-1, 3), *caps]) + bl.center


def test_blade_against_brute_force():
    h = 2.5e-4
    surface = _blade_surface(BLADE, h)
    er, et, ez = _blade_frame(BLADE)
    mid = np.asarray(BLADE.center) + (BLADE.root + BLADE.half_length) * er
    rng = np.random.default_rng(4)
    pts = mid + rng.uniform(-1, 1, (300, 3)) * (0.07, 0.07, 0.04)
    near = mid + rng.uniform(-1, 1, (100, 3)) * (0.055, 0.01, 0.025)
    pts = np.concatenate([pts, near])
    d, _ = _eval(BLADE, pts)
    gap = _brute(pts, surface) - np.abs(d)
    assert np.all(gap > -1e-12) and np.all(gap < h)
    far = np.abs(d) > 1e-9
    np.testing.assert_array_equal(d[far] < 0, _blade_inside(BLADE, pts)[far])
    assert np.max(np.abs(_eval(BLADE, surface[::50])[0])) < 1e-12
    corners = [
        np.asarray(BLADE.center) + r * er + t * et + z * ez
        for r in (BLADE.root, BLADE.root + 2 * BLADE.half_length)
        for t, z in BLADE.section().vertices
    ]
    assert np.max(np.abs(_eval(BLADE, np.array(corners))[0])) < 1e-12
    special = np.array(corners + [mid, np.asarray(BLADE.center), mid + 0.05 * ez, mid + 0.01 * et])
    special = np.concatenate([special, mid + _grid([-0.06, -0.03, -0.03], [0.06, 0.03, 0.03], 12)])
    _check_gradients(BLADE, pts[:150], special)


def test_blade_parametrisation():
    """Leading (+e_t) bottom edge bevelled, rake about e_r, cyclic axis convention."""
    bevelled = Blade((0.0, 0.0, 0.0), 0.05, 0.02, 0.005, bevel_deg=45.0)
    probe = np.array([[0.05, 0.0049, -0.0199], [0.05, -0.0049, -0.0195], [0.05, 0.005, -0.01]])
    d, _ = _eval(bevelled, probe)
    assert d[0] > 0 and d[1] < 0 and abs(d[2]) < 1e-12  # cut from the leading face, 2w / tan 45 up
    # turned a quarter counter-clockwise (now along +y, e_t = -x) and raked flat: the plate's normal is
    # +z, its height along -e_t = +x
    turned = Blade((0.0, 0.0, 0.0), 0.05, 0.02, 0.005, azimuth_deg=90.0, rake_deg=90.0)
    probe = np.array([[0.019, 0.05, 0.0], [0.0, 0.05, 0.0049], [0.0, 0.05, 0.0051], [0.05, 0.0, 0.0]])
    d, _ = _eval(turned, probe)
    assert d[0] < 0 and d[1] < 0 and d[2] > 0 and d[3] > 0
    bl2 = Blade((0.1, 0.2, 0.3), 0.05, 0.02, 0.005, azimuth_deg=70.0, rake_deg=20.0, bevel_deg=50.0)
    bl0 = Blade((0.3, 0.1, 0.2), 0.05, 0.02, 0.005, azimuth_deg=70.0, rake_deg=20.0, bevel_deg=50.0, axis=0)
    pts = np.array(bl2.center) + np.random.default_rng(5).uniform(-0.1, 0.1, (200, 3)) * (1.0, 1.0, 0.3)
    d2, _ = _eval(bl2, pts)
    assert np.any(d2 < 0) and np.any(d2 > 0)
    np.testing.assert_allclose(_eval(bl0, pts[:, [2, 0, 1]])[0], d2, atol=1e-15)


# --- all primitives --------------------------------------------------------------------------------

SAMPLED = [  # each body (as compiled above) with a box around it, lower and upper corner [m]
    (ELLIPSE, (-2.0, -1.5), (2.5, 1.5)),
    (Polygon(STAR), (-1.2, -1.1), (1.25, 1.2)),  # off its symmetry line x = 0
    (CYLINDER, (-0.55, -1.2, -0.4), (0.8, 0.9, 1.0)),  # off its axis
    (BLADE, (0.08, -0.2, 0.27), (0.17, -0.11, 0.33)),
    (ELLIPSE, (-2.0, -1.5, -1.0), (2.5, 1.5, 1.0)),  # in 3D: an elliptic cylinder
]


@pytest.mark.parametrize("body, lower, upper", SAMPLED)
def test_jit_grad_float32_broadcast_and_hashable(body, lower, upper):
    """Jitted value and gradient in float32 on broadcast coordinates (a sparse meshgrid) match the
    float64 ones; equal primitives are equal dict keys."""
    shape = (7, 4, 3)[: len(lower)]
    axes = [
        np.linspace(lo, hi, n).reshape([-1 if i == j else 1 for j in range(len(shape))])
        for i, (lo, hi, n) in enumerate(zip(lower, upper, shape))
    ]
    value_and_grad = jax.jit(jax.value_and_grad(lambda x: jnp.sum(body(x) ** 2)))
    v32, g32 = value_and_grad(tuple(jnp.asarray(c, jnp.float32) for c in axes))
    assert v32.dtype == jnp.float32
    assert all(g.dtype == jnp.float32 and g.shape == c.shape for g, c in zip(g32, axes))
    dense = np.stack([c.ravel() for c in np.broadcast_arrays(*axes)], axis=1)
    d, g = _eval(body, dense)
    np.testing.assert_allclose(v32, np.sum(d**2), rtol=1e-5)
    for i, c in enumerate(axes):
        expect = np.sum(
            (2 * d * g[:, i]).reshape(shape), axis=tuple(j for j in range(len(shape)) if c.shape[j] == 1)
        )
        np.testing.assert_allclose(np.asarray(g32[i]).ravel(), expect, rtol=1e-4, atol=1e-5 * np.sqrt(v32))
    same = type(body)(**{f: getattr(body, f) for f in body.__dataclass_fields__})
    assert same is not body and {body: 1}[same] == 1


def test_invalid_geometry_refused():
    with pytest.raises(ParameterError):
        Ellipse((0.0, 0.0), (1.0, 0.0))
    with pytest.raises(ParameterError):
        Polygon(((0.0, 0.0), (1.0, 1.0), (2.0, 2.0)))
    with pytest.raises(ParameterError):
        Cylinder((0.0, 0.0, 0.0), 1.0, 1.0, axis=3)
    with pytest.raises(ParameterError):  # the bevel would run past the blade's height
        Blade((0.0, 0.0, 0.0), 0.05, 0.02, 0.005, bevel_deg=10.0)


def test_rigid_motion_3d_turns_about_its_axis_right_handed():
    """omega about +z turns +x towards +y, about +x turns +y towards +z, about +y turns +z
    towards +x; torque about the same axis agrees."""
    from jaxgran.geometry.rigid import RigidMotion

    for axis, (a, b) in enumerate(((1, 2), (2, 0), (0, 1))):
        x = [jnp.zeros(1) for _ in range(3)]
        x[a] = jnp.ones(1)
        v = RigidMotion((0.0, 0.0, 0.0), omega=2.0, axis=axis).velocity_at(tuple(x), 0.0)
        expected = np.zeros(3)
        expected[b] = 2.0
        np.testing.assert_allclose(np.array([vi[0] for vi in v]), expected, atol=1e-15)
        back = RigidMotion((0.0, 0.0, 0.0), omega=np.pi / 2, axis=axis).to_body(tuple(x), 1.0)
        expected = np.zeros(3)
        expected[b] = -1.0  # the body frame at t = 0 is the world turned back by a quarter turn
        np.testing.assert_allclose(np.array([xi[0] for xi in back]), expected, atol=1e-12)
