#!/usr/bin/python3
"""Independent physically-based renderer for itertag datasets (itertag-dataset/1).

This renderer shares no code and no design with the project's own synthesiser:
it exists to test the detector on images whose quirks are not the project's.

It ray-traces every output sub-pixel through the configured OpenCV camera
(distortion included: each sub-pixel is undistorted iteratively and the ray is
intersected with the scene), shades the hits with a point-light model
(anisotropic Ward BRDF for machined metal, Lambert, ambient) and then runs a
camera chain: space-variant defocus, veiling glare, optional motion blur,
shot/read noise, CCD blooming, gamma/knee, aperture correction, analog PAL
bandwidth and line jitter, black level/gain and 8-bit quantisation.

Scenes
  flange  marks ring an empty centre on one plane (e.g. configs/pipe_flange.json):
          a turned steel flange with a bore, bolt holes (some with washers and
          hex/socket heads), gasket groove, stains, rust, pits, scratches,
          fingerprints, engraved text; pipe and dark cell behind.
  plate   any other layout (e.g. configs/knuckle.json): one machined face per
          mark plane, extruded to a base plate, drilled holes, bolts.
Marks are "dark" laser engravings or "bright" retro-reflective dots, as the
config says.

Usage
  /usr/bin/python3 scripts/independent_render.py --config configs/pipe_flange.json \\
      --out DIR --images N --seed S [--train-fraction 0.5]

Only numpy and PIL are used.  The same arguments give byte-identical output
(whatever --jobs is).
"""

import os as _os
for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    _os.environ.setdefault(_v, "1")      # one BLAS thread per worker: faster and reproducible

import argparse
import json
import math
import os
import shutil
import sys
import time

import numpy as np
from PIL import Image

RESAMPLE = getattr(Image, "Resampling", Image)
TOP, SIDE, WALL, BOTTOM = 1, 2, 3, 4
EPS_T = 1e-6
# a visible, non-difficult mark must keep at least this noise-free contrast
# (core mean against the median of the ring around it) in the 8-bit image
MIN_CONTRAST_DN = 8.0
MIN_CONTRAST_SIGMA = 3.0
F32 = np.float32


# =============================================================== small helpers
def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def normalize(v):
    n = np.sqrt(np.sum(v * v, axis=-1, keepdims=True))
    return v / np.maximum(n, 1e-12)


def dot(a, b):
    return np.sum(a * b, axis=-1)


def upsample(grid, h, w):
    img = Image.fromarray(np.ascontiguousarray(grid, dtype=F32), mode="F")
    return np.asarray(img.resize((int(w), int(h)), RESAMPLE.BICUBIC), dtype=F32)


def noise2(rng, h, w, cell):
    """Smooth random field of about unit std with features of `cell` texels."""
    cell = max(cell, 1.5)
    gh = max(3, int(math.ceil(h / cell)) + 3)
    gw = max(3, int(math.ceil(w / cell)) + 3)
    g = rng.standard_normal((gh, gw)).astype(F32)
    a = upsample(g, h, w)
    s = float(a.std())
    return (a - float(a.mean())) / (s + 1e-6)


def fractal(rng, h, w, cell, octaves=3, gain=0.5):
    out = np.zeros((h, w), F32)
    amp, tot = 1.0, 0.0
    for _ in range(octaves):
        out += amp * noise2(rng, h, w, cell)
        tot += amp * amp
        amp *= gain
        cell /= 2.0
        if cell < 1.5:
            break
    return out / math.sqrt(tot)


def noise1(rng, n, step, wavelength):
    """1-D smooth noise sampled every `step` over n samples, unit std."""
    k = max(2, int(wavelength / step))
    m = n // k + 3
    knots = rng.standard_normal(m)
    x = np.arange(n) / k
    y = np.interp(x, np.arange(m), knots)
    ker = np.ones(k) / k
    y = np.convolve(y, ker, mode="same")
    y = np.convolve(y, ker, mode="same")
    return ((y - y.mean()) / (y.std() + 1e-9)).astype(F32)


def convex_hull(pts):
    pts = sorted(set(map(tuple, np.round(np.asarray(pts, float), 9))))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lo, hi = [], []
    for p in pts:
        while len(lo) >= 2 and cross(lo[-2], lo[-1], p) <= 0:
            lo.pop()
        lo.append(p)
    for p in reversed(pts):
        while len(hi) >= 2 and cross(hi[-2], hi[-1], p) <= 0:
            hi.pop()
        hi.append(p)
    return np.array(lo[:-1] + hi[:-1])


def point_poly_dist(p, poly):
    """Signed distance (negative inside) of 2-D points p (n,2) to convex CCW polygon."""
    d = np.full(p.shape[0], -np.inf)
    m = len(poly)
    for i in range(m):
        a, b = poly[i], poly[(i + 1) % m]
        e = b - a
        nrm = np.array([e[1], -e[0]]) / np.hypot(*e)
        d = np.maximum(d, (p - a) @ nrm)
    return d


# =============================================================== rotations
def skew(k):
    return np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])


def rodrigues(rvec):
    r = np.asarray(rvec, dtype=float)
    th = float(np.linalg.norm(r))
    if th < 1e-12:
        return np.eye(3) + skew(r)
    k = r / th
    K = skew(k)
    return np.eye(3) + math.sin(th) * K + (1.0 - math.cos(th)) * (K @ K)


def rodrigues_inv(R):
    R = np.asarray(R, dtype=float)
    c = max(-1.0, min(1.0, (np.trace(R) - 1.0) / 2.0))
    th = math.acos(c)
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if th < 1e-8:
        return w / 2.0
    if th < math.pi - 1e-3:
        return w / (2.0 * math.sin(th)) * th
    S = (R + R.T) / 2.0
    kk = (S - c * np.eye(3)) / (1.0 - c)
    i = int(np.argmax(np.diag(kk)))
    k = kk[:, i] / math.sqrt(max(kk[i, i], 1e-300))
    if float(k @ w) < 0:
        k = -k
    return k * th


# =============================================================== camera
class Camera:
    def __init__(self, c):
        self.W = int(c["width"])
        self.H = int(c["height"])
        self.fx, self.fy = float(c["fx"]), float(c["fy"])
        self.cx, self.cy = float(c["cx"]), float(c["cy"])
        d = [float(x) for x in c.get("distortion", [0.0] * 5)] + [0.0] * 5
        self.k1, self.k2, self.p1, self.p2, self.k3 = d[:5]
        # largest normalised radius on which the radial map is monotonic
        r = np.linspace(1e-4, 4.0, 40000)
        r2 = r * r
        der = 1 + 3 * self.k1 * r2 + 5 * self.k2 * r2 * r2 + 7 * self.k3 * r2 ** 3
        bad = np.nonzero(der <= 0.05)[0]
        self.rmax = float(r[bad[0]]) * 0.98 if len(bad) else 4.0

    def distort(self, x, y):
        r2 = x * x + y * y
        rad = 1 + self.k1 * r2 + self.k2 * r2 * r2 + self.k3 * r2 ** 3
        xd = x * rad + 2 * self.p1 * x * y + self.p2 * (r2 + 2 * x * x)
        yd = y * rad + self.p1 * (r2 + 2 * y * y) + 2 * self.p2 * x * y
        return xd, yd

    def project(self, Pc):
        """Camera-frame points (...,3) -> u, v, ok (in front, inside the valid radius)."""
        Pc = np.asarray(Pc, dtype=float)
        z = Pc[..., 2]
        zs = np.where(z > 1e-9, z, 1e-9)
        x, y = Pc[..., 0] / zs, Pc[..., 1] / zs
        ok = (z > 1e-6) & (x * x + y * y < self.rmax ** 2)
        xd, yd = self.distort(x, y)
        return self.fx * xd + self.cx, self.fy * yd + self.cy, ok

    def undistort(self, u, v):
        xd = (np.asarray(u, float) - self.cx) / self.fx
        yd = (np.asarray(v, float) - self.cy) / self.fy
        x, y = xd.copy(), yd.copy()
        for _ in range(40):
            r2 = x * x + y * y
            rad = 1 + self.k1 * r2 + self.k2 * r2 * r2 + self.k3 * r2 ** 3
            dx = 2 * self.p1 * x * y + self.p2 * (r2 + 2 * x * x)
            dy = self.p1 * (r2 + 2 * y * y) + 2 * self.p2 * x * y
            x = (xd - dx) / rad
            y = (yd - dy) / rad
        return x, y

    def rays(self, u, v):
        x, y = self.undistort(u, v)
        d = np.stack([x, y, np.ones_like(x)], axis=-1)
        return normalize(d)


_RAY_CACHE = {}


def camera_rays(cam, S):
    key = (cam.W, cam.H, cam.fx, cam.fy, cam.cx, cam.cy, cam.k1, cam.k2, cam.p1,
           cam.p2, cam.k3, S)
    if key not in _RAY_CACHE:
        off = (np.arange(S) + 0.5) / S - 0.5
        us = (np.arange(cam.W)[:, None] + off[None, :]).ravel()
        vs = (np.arange(cam.H)[:, None] + off[None, :]).ravel()
        U, V = np.meshgrid(us, vs)
        d_sub = cam.rays(U, V).reshape(-1, 3)
        # check the round trip (undistortion accuracy)
        uu, vv, _ = cam.project(d_sub[:: 997])
        err = max(np.abs(uu - U.ravel()[:: 997]).max(), np.abs(vv - V.ravel()[:: 997]).max())
        if err > 1e-4:
            raise RuntimeError("undistortion failed to converge (%.2g px)" % err)
        Up, Vp = np.meshgrid(np.arange(cam.W, dtype=float), np.arange(cam.H, dtype=float))
        d_pix = cam.rays(Up, Vp)
        _RAY_CACHE[key] = (d_sub, d_pix)
    return _RAY_CACHE[key]


# =============================================================== poses
def sample_pose(rng, wr):
    dmin, dmax = [float(x) for x in wr["distance_mm"]]
    D = rng.uniform(dmin, dmax)
    tmax = math.radians(float(wr["max_tilt_deg"]))
    tilt = math.acos(rng.uniform(math.cos(tmax), 1.0))      # uniform over the cap
    psi = rng.uniform(0.0, 2 * math.pi)
    rmin, rmax = [float(x) for x in wr["roll_deg"]]
    roll = math.radians(rng.uniform(rmin, rmax))
    amax = math.radians(float(wr["max_off_axis_deg"]))
    off = math.acos(rng.uniform(math.cos(amax), 1.0))
    phi = rng.uniform(0.0, 2 * math.pi)
    base = np.diag([1.0, -1.0, -1.0])                       # object +z faces the camera
    Rt = rodrigues(np.array([math.cos(psi), math.sin(psi), 0.0]) * tilt)
    Rr = rodrigues(np.array([0.0, 0.0, roll]))
    R = Rr @ Rt @ base
    t = D * np.array([math.sin(off) * math.cos(phi), math.sin(off) * math.sin(phi), math.cos(off)])
    rvec = rodrigues_inv(R)
    return rvec, t


# =============================================================== scene parts
class Face:
    """A textured planar surface with an in-plane frame (o, u, v, n)."""

    def __init__(self, o, u, v, n, half_extent, s, rng, finish, mat):
        self.o, self.u, self.v, self.n = [np.asarray(a, float) for a in (o, u, v, n)]
        self.s = float(s)
        ext = float(half_extent) + 2.0
        self.u0 = self.v0 = -ext
        self.nt = int(math.ceil(2 * ext / s)) + 2
        self.finish = finish
        self.mat = mat
        self.marks = []
        self.holes = []          # (cu, cv, r, depth, through, chamfer)
        self.chamfers = []       # (cu, cv, radius, width, +1 outer edge / -1 hole edge)
        self.ring = None
        self.centre = (0.0, 0.0)
        self.dir = 0.0
        nt = self.nt
        self.A = 1.0 + mat["albedo_var"] * fractal(rng, nt, nt, 15.0 / s, 3) \
            + 0.4 * mat["albedo_var"] * fractal(rng, nt, nt, 2.5 / s, 2)
        self.KS = 1.0 + mat["spec_var"] * fractal(rng, nt, nt, 8.0 / s, 3)
        self.HZ = np.full((nt, nt), mat["haze0"], F32)
        self.Hgt = np.zeros((nt, nt), F32)

    # texture windows -----------------------------------------------------
    def window(self, cu, cv, rad):
        s = self.s
        j0 = int(math.floor((cu - rad - self.u0) / s))
        j1 = int(math.ceil((cu + rad - self.u0) / s)) + 1
        i0 = int(math.floor((cv - rad - self.v0) / s))
        i1 = int(math.ceil((cv + rad - self.v0) / s)) + 1
        j0, i0 = max(j0, 0), max(i0, 0)
        j1, i1 = min(j1, self.nt), min(i1, self.nt)
        if j1 <= j0 or i1 <= i0:
            return None
        U = (self.u0 + s * np.arange(j0, j1, dtype=F32))[None, :]
        V = (self.v0 + s * np.arange(i0, i1, dtype=F32))[:, None]
        return (slice(i0, i1), slice(j0, j1), U, V)

    def finalize(self):
        gy, gx = np.gradient(self.Hgt, self.s)
        self.HZ = np.clip(self.HZ, 0, 1)
        self.KS = np.maximum(self.KS, 0.02)
        self.A = np.maximum(self.A, 0.02)
        self.tex = np.stack([self.A, self.KS, self.HZ, gx.astype(F32), gy.astype(F32)])
        del self.A, self.KS, self.HZ, self.Hgt

    def to_uv(self, P):
        d = P - self.o
        return dot(d, self.u), dot(d, self.v)

    def point(self, cu, cv):
        return self.o + cu * self.u + cv * self.v

    def sample(self, uu, vv):
        x = np.clip((uu - self.u0) / self.s, 0, self.nt - 1.001)
        y = np.clip((vv - self.v0) / self.s, 0, self.nt - 1.001)
        j = x.astype(np.int32)
        i = y.astype(np.int32)
        fx = (x - j).astype(F32)
        fy = (y - i).astype(F32)
        t = self.tex
        a = t[:, i, j] * (1 - fx) + t[:, i, j + 1] * fx
        b = t[:, i + 1, j] * (1 - fx) + t[:, i + 1, j + 1] * fx
        return a * (1 - fy) + b * fy


class Mark:
    def __init__(self, mid, p, n, face, R, params):
        self.id, self.p, self.n, self.face, self.R = mid, np.asarray(p, float), np.asarray(n, float), face, R
        self.prm = params
        self.cu, self.cv = [float(x) for x in face.to_uv(self.p[None, :])]
        self.solid = None


class Solid:
    face = None
    holes = ()

    def pockets(self, O, D, t, part, aux):
        """Turn top-face hits inside a hole into hits on the pocket wall/bottom."""
        face = self.face
        if face is None or not face.holes:
            return t, part, aux
        top = np.nonzero(part == TOP)[0]
        if len(top) == 0:
            return t, part, aux
        Ot = O if O.ndim == 1 else O[top]
        P = Ot + t[top, None] * D[top]
        uu, vv = face.to_uv(P)
        n = face.n
        for k, (cu, cv, r, depth, through, _) in enumerate(face.holes):
            ins = (uu - cu) ** 2 + (vv - cv) ** 2 < r * r
            if not ins.any():
                continue
            idx = top[ins]
            Oi = O if O.ndim == 1 else O[idx]
            Di = D[idx]
            c3 = face.point(cu, cv)
            w = Oi - c3
            w = w - (w @ n if w.ndim == 1 else dot(w, n))[..., None] * n
            dn = Di @ n
            Dp = Di - dn[:, None] * n
            a = np.maximum(dot(Dp, Dp), 1e-18)
            b = 2 * (Dp @ w if w.ndim == 1 else dot(Dp, w))
            c = (w @ w if w.ndim == 1 else dot(w, w)) - r * r
            disc = np.maximum(b * b - 4 * a * c, 0)
            t2 = (-b + np.sqrt(disc)) / (2 * a)
            h0 = (Oi - c3) @ n if Oi.ndim == 1 else dot(Oi - c3, n)
            h2 = h0 + t2 * dn
            wall = h2 >= -depth
            tb = (-depth - h0) / np.where(dn != 0, dn, -1e-12)
            nt_ = np.where(wall, t2, tb)
            npart = np.where(wall, WALL, BOTTOM)
            if through:
                nt_ = np.where(wall, t2, np.inf)
            t[idx] = nt_
            part[idx] = np.where(np.isfinite(nt_), npart, 0)
            aux[idx] = k
        return t, part, aux


class CylSolid(Solid):
    """Solid cylinder along object z: centre (cx, cy), radius R, z in [z0, z1]."""

    def __init__(self, cx, cy, R, z0, z1, face=None, mat_top=None, mat_side=None, name=""):
        self.cx, self.cy, self.R, self.z0, self.z1 = cx, cy, R, z0, z1
        self.face, self.mat_top, self.mat_side, self.name = face, mat_top, mat_side, name
        self.bbox = np.array([[cx - R, cy - R, z0], [cx + R, cy + R, z1]])
        self.sphere = (np.array([cx, cy, (z0 + z1) / 2]), math.sqrt(R * R + ((z1 - z0) / 2) ** 2))

    def intersect(self, O, D):
        n = D.shape[0]
        Ob = np.broadcast_to(O, (n, 3))
        ox, oy, oz = Ob[:, 0] - self.cx, Ob[:, 1] - self.cy, Ob[:, 2]
        dx, dy, dz = D[:, 0], D[:, 1], D[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1 = (self.z0 - oz) / dz
            t2 = (self.z1 - oz) / dz
        tzi, tzo = np.fmin(t1, t2), np.fmax(t1, t2)
        par = dz == 0
        if par.any():
            inside = (oz >= self.z0) & (oz <= self.z1)
            tzi = np.where(par, np.where(inside, -np.inf, np.inf), tzi)
            tzo = np.where(par, np.where(inside, np.inf, -np.inf), tzo)
        a = dx * dx + dy * dy
        b = 2 * (ox * dx + oy * dy)
        c = ox * ox + oy * oy - self.R ** 2
        disc = b * b - 4 * a * c
        sq = np.sqrt(np.maximum(disc, 0))
        aa = np.maximum(a, 1e-300)
        tci = np.where(disc >= 0, (-b - sq) / (2 * aa), np.inf)
        tco = np.where(disc >= 0, (-b + sq) / (2 * aa), -np.inf)
        ax0 = a < 1e-15
        if ax0.any():
            tci = np.where(ax0, np.where(c <= 0, -np.inf, np.inf), tci)
            tco = np.where(ax0, np.where(c <= 0, np.inf, -np.inf), tco)
        ti = np.maximum(tzi, tci)
        to = np.minimum(tzo, tco)
        hit = (ti <= to) & (ti > EPS_T)
        t = np.where(hit, ti, np.inf)
        side = tci > tzi
        part = np.where(hit, np.where(side, SIDE, np.where(dz < 0, TOP, SIDE)), 0).astype(np.int8)
        aux = np.where(side, -1, -2).astype(np.int16)     # -2: bottom cap
        return self.pockets(O, D, t, part, aux)

    def side_normal(self, P, aux):
        nrm = np.zeros_like(P)
        nrm[:, 0] = P[:, 0] - self.cx
        nrm[:, 1] = P[:, 1] - self.cy
        nrm = normalize(nrm)
        nrm[aux == -2] = (0, 0, -1)
        return nrm


class PrismSolid(Solid):
    """Convex polyhedron n_k . p <= d_k; plane 0 is the top (the face)."""

    def __init__(self, N, d, verts, face=None, mat_top=None, mat_side=None, name=""):
        self.N = np.asarray(N, float)
        self.d = np.asarray(d, float)
        self.face, self.mat_top, self.mat_side, self.name = face, mat_top, mat_side, name
        verts = np.asarray(verts, float)
        self.bbox = np.array([verts.min(0), verts.max(0)])
        c = verts.mean(0)
        self.sphere = (c, float(np.sqrt(((verts - c) ** 2).sum(1)).max()))

    def intersect(self, O, D):
        num = self.d[None, :] - np.atleast_2d(O) @ self.N.T
        den = D @ self.N.T
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = num / den
        ent = den < 0
        ext = den > 0
        tin = np.where(ent, tt, -np.inf)
        pin = np.argmax(tin, axis=1)
        tin = tin.max(axis=1)
        tout = np.where(ext, tt, np.inf).min(axis=1)
        bad = ((den == 0) & (num < 0)).any(axis=1)
        hit = (tin <= tout) & (tin > EPS_T) & ~bad
        t = np.where(hit, tin, np.inf)
        part = np.where(hit, np.where(pin == 0, TOP, SIDE), 0).astype(np.int8)
        aux = pin.astype(np.int16)
        return self.pockets(O, D, t, part, aux)

    def side_normal(self, P, aux):
        return self.N[np.clip(aux, 0, len(self.N) - 1)].astype(P.dtype)


def prism_from_polygon(poly, z0, z1):
    """Vertical convex prism over a CCW polygon (object xy), z in [z0, z1]."""
    N = [[0, 0, 1.0]]
    d = [z1]
    m = len(poly)
    for i in range(m):
        a, b = poly[i], poly[(i + 1) % m]
        e = b - a
        nn = np.array([e[1], -e[0], 0.0]) / np.hypot(*e)
        N.append(nn)
        d.append(float(nn[:2] @ a))
    N.append([0, 0, -1.0])
    d.append(-z0)
    verts = [[p[0], p[1], z] for p in poly for z in (z0, z1)]
    return np.array(N), np.array(d), np.array(verts)


# =============================================================== the renderer
class ImageRenderer:
    def __init__(self, cfg, cam, S, seed, index, occlusion, scene_kind):
        self.cfg, self.cam, self.S = cfg, cam, S
        self.rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index), 0x1D3])
        self.appearance = cfg["marker"]["appearance"]
        self.Rmark = float(cfg["marker"]["diameter_mm"]) / 2.0
        self.occlusion = occlusion
        self.scene_kind = scene_kind

    # ---------------------------------------------------------------- pose
    def setup_pose(self):
        rvec, t = sample_pose(self.rng, self.cfg["working_range"])
        self.rvec = rvec
        self.tvec = t
        self.R = rodrigues(rvec)
        self.C = -self.R.T @ t                       # camera centre in object frame
        self.z0 = float(t[2])

    def cam_to_obj_dir(self, d):
        return d @ self.R                            # R^T d for row vectors

    def obj_to_cam(self, P):
        return P @ self.R.T + self.tvec

    # ---------------------------------------------------------------- materials
    def metal_mat(self, kind):
        r = self.rng
        if kind == "turned":
            return dict(rho_d=r.uniform(0.10, 0.28), rho_s=r.uniform(0.2, 0.6),
                        ax=r.uniform(0.12, 0.45), ay=r.uniform(0.015, 0.06),
                        rho_b=r.uniform(0.02, 0.08), alpha_b=r.uniform(0.25, 0.5),
                        rho_h=r.uniform(0.05, 0.2), albedo_var=r.uniform(0.03, 0.12),
                        spec_var=r.uniform(0.05, 0.3), haze0=r.uniform(0.0, 0.25))
        if kind in ("brushed", "milled"):
            return dict(rho_d=r.uniform(0.12, 0.32), rho_s=r.uniform(0.15, 0.5),
                        ax=r.uniform(0.15, 0.4), ay=r.uniform(0.03, 0.1),
                        rho_b=r.uniform(0.02, 0.1), alpha_b=r.uniform(0.25, 0.5),
                        rho_h=r.uniform(0.05, 0.2), albedo_var=r.uniform(0.03, 0.12),
                        spec_var=r.uniform(0.05, 0.3), haze0=r.uniform(0.0, 0.25))
        if kind == "blasted":
            a = r.uniform(0.22, 0.4)
            return dict(rho_d=r.uniform(0.22, 0.42), rho_s=r.uniform(0.05, 0.2),
                        ax=a, ay=a, rho_b=r.uniform(0.02, 0.06), alpha_b=0.5,
                        rho_h=r.uniform(0.02, 0.08), albedo_var=r.uniform(0.04, 0.12),
                        spec_var=r.uniform(0.05, 0.2), haze0=r.uniform(0.0, 0.2))
        # painted
        return dict(rho_d=r.uniform(0.2, 0.55), rho_s=r.uniform(0.02, 0.07),
                    ax=0.2, ay=0.2, rho_b=0.0, alpha_b=0.3, rho_h=0.02,
                    albedo_var=r.uniform(0.02, 0.08), spec_var=0.1, haze0=0.0)

    def plain_mat(self, rho_d=None, rho_s=None, alpha=None):
        r = self.rng
        return dict(rho_d=r.uniform(0.12, 0.3) if rho_d is None else rho_d,
                    rho_s=r.uniform(0.2, 0.6) if rho_s is None else rho_s,
                    alpha=r.uniform(0.08, 0.3) if alpha is None else alpha)

    def mark_params(self):
        r = self.rng
        if self.appearance == "dark":
            u = r.uniform()
            if u < 0.3:
                cd = r.uniform(0.18, 0.32)
            elif u < 0.7:
                cd = r.uniform(0.32, 0.55)
            else:
                cd = r.uniform(0.55, 0.85)
            return dict(cd=cd, cs=r.uniform(0.85, 1.0), rho_m=r.uniform(0.0, 0.04),
                        edge=r.uniform(0.08, 0.5), grad=r.uniform(-0.25, 0.25),
                        blotch=r.uniform(0.0, 0.25), burr=r.uniform() < 0.35,
                        burr_w=r.uniform(0.1, 0.35), burr_a=r.uniform(0.05, 0.25),
                        burr_s=r.uniform(0.0, 0.4), wear=r.uniform() < 0.2,
                        rscale=1.0)
        # retro-reflection coefficient relative to the metal's diffuse albedo: glass-bead
        # sheeting returns tens to hundreds of times what a matt surface does near the
        # light's direction (falling off with the observation angle, see shade())
        return dict(ratio=math.exp(r.uniform(math.log(10.0), math.log(150.0))), edge=r.uniform(0.03, 0.15),
                    blotch=r.uniform(0.0, 0.15), ring=r.uniform() < 0.3,
                    ring_out=r.uniform(1.4, 2.0), dirt=r.uniform() < 0.2,
                    rscale=1.0, obs0=r.uniform(1.5, 4.0))

    def finalize_mark_params(self, mk):
        """Per-mark jitter of the per-image parameters, and the random wave sets."""
        r = self.rng
        p = dict(mk.prm)
        if self.appearance == "dark":
            p["cd"] = float(np.clip(p["cd"] * r.uniform(0.8, 1.2), 0.12, 0.9))
            p["burr"] = p["burr"] and r.uniform() < 0.8
            p["wear"] = p["wear"] and r.uniform() < 0.6
            p["wear_amt"] = r.uniform(0.25, 0.55)
            p["wear_dir"] = r.uniform(0, 2 * math.pi)
            p["wear_off"] = r.uniform(-0.5, 0.5)
        else:
            p["ratio"] = p["ratio"] * r.uniform(0.8, 1.25)
            p["dirt_dir"] = r.uniform(0, 2 * math.pi)
            p["dirt_amt"] = r.uniform(0.2, 0.5)
        k = r.uniform(2 * math.pi / 1.5, 2 * math.pi / 0.35, 6)
        ang = r.uniform(0, 2 * math.pi, 6)
        p["waves"] = (k * np.cos(ang), k * np.sin(ang), r.uniform(0, 2 * math.pi, 6))
        mk.prm = p

    # ---------------------------------------------------------------- scene
    def build_scene(self):
        cfg = self.cfg
        marks = cfg["markers"]
        P = np.array([m["position_mm"] for m in marks], float)
        Nn = np.array([m.get("normal", [0, 0, 1]) for m in marks], float)
        Nn = Nn / np.linalg.norm(Nn, axis=1, keepdims=True)
        planar = np.all(np.abs(P[:, 2]) < 1e-6) and np.all(Nn[:, 2] > 1 - 1e-9)
        rad = np.hypot(P[:, 0], P[:, 1])
        ang = np.sort(np.arctan2(P[:, 1], P[:, 0]))
        gaps = np.diff(np.concatenate([ang, ang[:1] + 2 * math.pi]))
        ring = planar and rad.min() > max(0.45 * rad.max(), 4 * self.Rmark) and gaps.max() < math.radians(150)
        kind = self.scene_kind
        if kind == "auto":
            kind = "flange" if ring else "plate"
        self.kind = kind
        # texture resolution: a little finer than the sub-sample footprint at the nearest
        zmin = max(50.0, float(cfg["working_range"]["distance_mm"][0]) - rad.max() * 0.6)
        self.tex_s = float(np.clip(zmin / self.cam.fx / self.S * 0.9, 0.06, 0.4))
        self.solids = []
        self.marks = []
        if kind == "flange":
            self.build_flange(P, Nn)
        else:
            self.build_plate(P, Nn)
        self.build_background()
        self.build_lights()

    def add_marks(self, face, ids, P, Nn, solid):
        base = self.mark_params()
        for i in ids:
            mk = Mark(int(self.cfg["markers"][i]["id"]), P[i], Nn[i], face, self.Rmark, base)
            self.finalize_mark_params(mk)
            mk.solid = solid
            face.marks.append(mk)
            self.marks.append(mk)

    # -------------------------------------------------------------- flange
    def build_flange(self, P, Nn):
        r = self.rng
        Rm = self.Rmark
        rad = np.hypot(P[:, 0], P[:, 1])
        rmin, rmax = rad.min(), rad.max()
        ang = np.arctan2(P[:, 1], P[:, 0])
        R_b = rmin - Rm - r.uniform(6.0, 20.0)
        R_b = max(R_b, 0.35 * rmin, 5.0)
        T = r.uniform(12.0, 30.0)
        R_h = r.uniform(4.5, 8.0) * Rm / 1.5 if Rm > 1.5 else r.uniform(4.5, 8.0)
        holes = []
        bolts = r.uniform() > 0.35
        bolt_frac = r.uniform(0.4, 1.0) if bolts else 0.0
        rw_fac = r.uniform(1.5, 1.85)
        layout_b = r.uniform() < 0.45
        placed = None
        if layout_b:
            for _ in range(300):
                N = int(r.integers(6, 13))
                Rbc = r.uniform(rmin, rmax)
                ph = r.uniform(0, 2 * math.pi)
                hc = np.array([[Rbc * math.cos(ph + 2 * math.pi * k / N),
                                Rbc * math.sin(ph + 2 * math.pi * k / N)] for k in range(N)])
                dmin = np.sqrt(((hc[:, None, :] - P[None, :, :2]) ** 2).sum(-1)).min(1)
                if np.all(dmin > R_h + Rm + 2.5) and 2 * math.pi * Rbc / N > 2.6 * R_h * rw_fac:
                    placed = (hc, dmin, Rbc)
                    break
        if placed is None:
            N = int(r.integers(6, 13))
            Rbc = rmax + Rm + r.uniform(2.5, 10.0) + R_h * rw_fac
            Rbc = max(Rbc, N * 2.7 * R_h * rw_fac / (2 * math.pi))
            ph = r.uniform(0, 2 * math.pi)
            hc = np.array([[Rbc * math.cos(ph + 2 * math.pi * k / N),
                            Rbc * math.sin(ph + 2 * math.pi * k / N)] for k in range(N)])
            dmin = np.sqrt(((hc[:, None, :] - P[None, :, :2]) ** 2).sum(-1)).min(1)
            R_o = Rbc + R_h * rw_fac + r.uniform(4.0, 20.0)
        else:
            hc, dmin, Rbc = placed
            R_o = max(rmax + Rm + r.uniform(12.0, 35.0), Rbc + R_h * rw_fac + 4.0)
        self.flange_geom = dict(R_b=R_b, R_o=R_o, Rbc=Rbc, R_h=R_h, T=T)
        fin = "turned"
        mat = self.metal_mat(fin)
        face = Face([0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], R_o, self.tex_s, r, fin, mat)
        face.centre = (0.0, 0.0)
        self.make_rings(face, R_o + 3)
        L_bore = r.uniform(150.0, 800.0)
        wall_mat = dict(rho_d=r.uniform(0.04, 0.18), rho_s=r.uniform(0.02, 0.15), alpha=0.3,
                        soot=r.uniform(15.0, 80.0))
        face.holes.append((0.0, 0.0, R_b, T, True, r.uniform(0.3, 1.5)))
        for k in range(len(hc)):
            face.holes.append((float(hc[k, 0]), float(hc[k, 1]), R_h, T, True, r.uniform(0.2, 1.0)))
        face.chamfers.append((0.0, 0.0, R_o, r.uniform(0.4, 2.0), +1))
        for (cu, cv, rr, dep, thr, ch) in face.holes:
            face.chamfers.append((cu, cv, rr, ch, -1))
        self.wall_mat = wall_mat
        # face features
        keep = [(P[i, 0], P[i, 1], Rm) for i in range(len(P))]
        forbid = [(h[0], h[1], h[2] * (rw_fac if bolts else 1.0)) for h in face.holes[1:]]
        self.add_surface_features(face, keep, forbid, inner=R_b + 1.5, outer=R_o - 1.5,
                                  flange=(R_b, R_o, rmin - Rm, rmax + Rm, Rbc, R_h * rw_fac))
        face.finalize()
        flange = CylSolid(0.0, 0.0, R_o, -T, 0.0, face=face,
                          mat_side=dict(rho_d=r.uniform(0.1, 0.25), rho_s=r.uniform(0.2, 0.5),
                                        alpha=r.uniform(0.1, 0.3)), name="flange")
        self.solids.append(flange)
        self.faces = [face]
        # pipe behind the flange (its bore continues the flange bore)
        R_p = min(R_b + r.uniform(3.0, 10.0), R_o - 2.0)
        pface = Face([0, 0, -T], [1, 0, 0], [0, 1, 0], [0, 0, 1], R_p, 1.0, r, "blasted",
                     self.metal_mat("blasted"))
        pface.holes.append((0.0, 0.0, R_b, L_bore, False, 0.0))
        pface.finalize()
        pipe = CylSolid(0.0, 0.0, R_p, -T - L_bore, -T, face=pface,
                        mat_side=dict(rho_d=r.uniform(0.08, 0.2), rho_s=r.uniform(0.1, 0.4),
                                      alpha=r.uniform(0.15, 0.35)), name="pipe")
        pipe.hidden_top = True
        self.solids.append(pipe)
        self.add_marks(face, range(len(P)), P, Nn, flange)
        # bolts
        self.casters = []
        if bolts:
            for k in range(len(hc)):
                if r.uniform() > bolt_frac:
                    continue
                rw = R_h * rw_fac
                if dmin[k] - Rm - 1.0 < rw:
                    rw = dmin[k] - Rm - 1.0
                if rw < R_h * 1.2:
                    continue
                self.add_bolt(float(hc[k, 0]), float(hc[k, 1]), 0.0, R_h, rw)

    def add_bolt(self, x, y, z, R_h, rw):
        r = self.rng
        hw = r.uniform(1.5, 3.5)
        wmat = self.plain_mat()
        washer = CylSolid(x, y, rw, z, z + hw, mat_top=wmat, mat_side=wmat, name="washer")
        self.solids.append(washer)
        self.casters.append(washer)
        hmat = self.plain_mat(rho_s=r.uniform(0.05, 0.3), alpha=r.uniform(0.18, 0.45))
        if r.uniform() < 0.6:
            s_af = min(2 * R_h * r.uniform(1.3, 1.6), 2 * rw * 0.95 * math.sqrt(3) / 2)
            hh = 2 * R_h * r.uniform(0.5, 0.8)
            rc = s_af / math.sqrt(3)
            a0 = r.uniform(0, math.pi / 3)
            poly = np.array([[x + rc * math.cos(a0 + k * math.pi / 3), y + rc * math.sin(a0 + k * math.pi / 3)]
                             for k in range(6)])
            N, d, verts = prism_from_polygon(poly, z + hw, z + hw + hh)
            head = PrismSolid(N, d, verts, mat_top=hmat, mat_side=hmat, name="hexhead")
            if r.uniform() < 0.3:   # nut: threaded stud sticks out
                st = CylSolid(x, y, R_h * 0.8, z + hw + hh, z + hw + hh + r.uniform(3, 9),
                              mat_top=self.plain_mat(), mat_side=self.plain_mat(), name="stud")
                self.solids.append(st)
                self.casters.append(st)
        else:
            rc = rw * r.uniform(0.75, 0.92)
            hh = 2 * R_h * r.uniform(0.8, 1.0)
            hmat = dict(hmat)
            hmat["socket"] = (x, y, rc * 0.42, r.uniform(0, math.pi / 3))
            head = CylSolid(x, y, rc, z + hw, z + hw + hh, mat_top=hmat, mat_side=hmat, name="capscrew")
        self.solids.append(head)
        self.casters.append(head)

    def make_rings(self, face, rmax):
        r = self.rng
        step = 0.05
        n = int(rmax / step) + 10
        ra = r.uniform(0.02, 0.08) * noise1(r, n, step, r.uniform(0.6, 1.5)) \
            + r.uniform(0.02, 0.08) * noise1(r, n, step, r.uniform(2.0, 8.0))
        rs = r.uniform(0.05, 0.25) * noise1(r, n, step, r.uniform(0.6, 2.0)) \
            + r.uniform(0.05, 0.3) * noise1(r, n, step, r.uniform(3.0, 15.0))
        face.ring = (np.arange(n) * step, ra.astype(F32), rs.astype(F32))

    # -------------------------------------------------------------- features
    def free_spot(self, face, keep, forbid, clear, lo, hi, flange, tries=60, near=None):
        r = self.rng
        for _ in range(tries):
            if near is not None:
                a = r.uniform(0, 2 * math.pi)
                d = r.uniform(*near[2:4])
                cu, cv = near[0] + d * math.cos(a), near[1] + d * math.sin(a)
            elif flange is not None:
                rr = math.sqrt(r.uniform(lo ** 2, hi ** 2))
                a = r.uniform(0, 2 * math.pi)
                cu, cv = rr * math.cos(a), rr * math.sin(a)
            else:
                cu, cv = r.uniform(lo[0], hi[0]), r.uniform(lo[1], hi[1])
            if flange is not None:
                rr = math.hypot(cu, cv)
                if rr - clear < lo or rr + clear > hi:
                    continue
            elif self.face_poly is not None:
                if point_poly_dist(np.array([[cu, cv]]), self.face_poly)[0] > -clear:
                    continue
            ok = all(math.hypot(cu - k[0], cv - k[1]) > k[2] + clear for k in keep)
            ok = ok and all(math.hypot(cu - k[0], cv - k[1]) > k[2] + clear for k in forbid)
            if ok:
                return cu, cv
        return None

    def add_surface_features(self, face, keep, forbid, inner, outer, flange=None, lo=None, hi=None):
        """Stains, rust, pits, scratches, fingerprints, engraved text, grooves."""
        r = self.rng
        s = face.s
        self.face_poly = getattr(self, "face_poly", None) if flange is None else None
        if flange is not None:
            lo_, hi_ = inner, outer
        else:
            lo_, hi_ = lo, hi
        # gasket groove / raised-face step on the flange
        if flange is not None:
            R_b, R_o, mlo, mhi, Rbc, rw = flange
            bands = [(R_b + 2, mlo - 2)]
            if Rbc - rw > mhi + 2:
                bands.append((mhi + 2, Rbc - rw - 2))
            else:
                bands.append((mhi + 2, R_o - 2))
            for (a, b) in bands:
                if b - a > 5 and r.uniform() < 0.35:
                    gw = r.uniform(2.0, min(4.5, b - a - 2))
                    gr = r.uniform(a + gw / 2 + 0.5, b - gw / 2 - 0.5)
                    self.draw_groove(face, gr, gw, r.uniform(0.4, 1.2))
                elif b - a > 3 and r.uniform() < 0.3:
                    self.draw_step(face, r.uniform(a + 1, b - 1), r.uniform(0.5, 1.5))
        # large stains / oxide discolouration
        for _ in range(int(r.integers(0, 5))):
            rad = r.uniform(6.0, 40.0)
            c = self.free_spot(face, [], [], 0, lo_, hi_, flange)
            if c is None:
                continue
            w = face.window(c[0], c[1], rad * 1.3)
            if w is None:
                continue
            si, sj, U, V = w
            h, ww = si.stop - si.start, sj.stop - sj.start
            rho = np.sqrt((U - c[0]) ** 2 + (V - c[1]) ** 2) / rad
            m = smoothstep((1 - rho) * 2.2 + 0.9 * fractal(r, h, ww, rad / 3 / s, 3) - 0.6)
            dA = r.uniform(0.08, 0.35) if r.uniform() < 0.8 else -r.uniform(0.05, 0.15)
            face.A[si, sj] *= 1 - dA * m
            face.KS[si, sj] *= 1 - r.uniform(0.2, 0.7) * m
            face.HZ[si, sj] += r.uniform(0.0, 0.4) * m
            tide = r.uniform(0, 0.25)
            face.A[si, sj] *= 1 - tide * 4 * m * (1 - m)
        # rust spots in clusters
        if r.uniform() < 0.6:
            for _ in range(int(r.integers(1, 5))):
                cc = self.free_spot(face, [], [], 0, lo_, hi_, flange)
                if cc is None:
                    continue
                for _ in range(int(r.integers(1, 9))):
                    rr = r.uniform(0.25, 1.2)
                    c = self.free_spot(face, keep, forbid, rr * 1.5 + 0.3, lo_, hi_, flange, 10,
                                       near=(cc[0], cc[1], 0.0, 10.0))
                    if c is None:
                        continue
                    self.draw_blob(face, c, rr, dark=r.uniform(0.3, 0.75), ks=0.8, hgt=0.02,
                                   halo=r.uniform(0.05, 0.15), irregular=0.35)
        # pits, dents, spatter (some near marks)
        for k in range(int(r.integers(4, 19))):
            rr = r.uniform(0.5, 2.5) * max(1.0, self.Rmark / 1.5)
            near = None
            if k < 3 and r.uniform() < 0.5:
                mk = keep[int(r.integers(len(keep)))]
                near = (mk[0], mk[1], mk[2] + rr + 1.0, mk[2] + rr + 4.0)
            c = self.free_spot(face, keep, forbid, rr + 0.3, lo_, hi_, flange, 40, near=near)
            if c is None:
                continue
            bump = r.uniform() < 0.25
            self.draw_blob(face, c, rr, dark=r.uniform(0.0, 0.5) if not bump else 0.0,
                           ks=r.uniform(0.0, 0.6), hgt=(1 if bump else -1) * r.uniform(0.02, 0.15) * rr,
                           halo=0.0, irregular=0.25)
        # scratches
        nsc = int(r.integers(10, 61))
        group_dir = r.uniform(0, math.pi)
        for k in range(nsc):
            length = math.exp(r.uniform(math.log(3.0), math.log(60.0)))
            width = math.exp(r.uniform(math.log(0.04), math.log(0.35)))
            if k < 3 and r.uniform() < 0.5:
                mk = keep[int(r.integers(len(keep)))]
                a = r.uniform(0, math.pi)
                off = r.uniform(-2.0, 2.0)
                c = (mk[0] - off * math.sin(a), mk[1] + off * math.cos(a))
            else:
                c = self.free_spot(face, [], [], 0, lo_, hi_, flange)
                if c is None:
                    continue
                a = group_dir + r.normal(0, 0.08) if r.uniform() < 0.3 else r.uniform(0, math.pi)
            bright = r.uniform() < 0.55
            val = r.uniform(1.3, 2.5) if bright else r.uniform(0.3, 0.8)
            curv = 0.0 if r.uniform() < 0.7 else r.uniform(-1, 1) / r.uniform(20.0, 150.0)
            self.draw_scratch(face, c, a, length, width, val, r.uniform(0.3, 1.0), curv)
        # fingerprints / smudges
        if r.uniform() < 0.4:
            for _ in range(int(r.integers(1, 4))):
                c = self.free_spot(face, [], [], 0, lo_, hi_, flange)
                if c is None:
                    continue
                self.draw_smudge(face, c, fingerprint=r.uniform() < 0.6)
        # laser-engraved text (part number): dark strokes like the marks
        if r.uniform() < 0.35 and self.appearance == "dark":
            hch = r.uniform(2.0, 4.0)
            nch = int(r.integers(4, 11))
            c = None
            for _ in range(40):
                c0 = self.free_spot(face, keep, forbid, nch * hch * 0.4 + 4.0, lo_, hi_, flange, 5)
                if c0 is not None:
                    c = c0
                    break
            if c is not None:
                self.draw_text(face, c, hch, nch)

    def draw_blob(self, face, c, rr, dark, ks, hgt, halo, irregular):
        r = self.rng
        w = face.window(c[0], c[1], rr * (3.2 if halo else 1.3))
        if w is None:
            return
        si, sj, U, V = w
        du, dv = U - c[0], V - c[1]
        th = np.arctan2(dv, du)
        rth = np.ones_like(th)
        for k in range(2, 6):
            rth = rth + irregular * r.uniform(0, 1) / (k - 1) * np.cos(k * th + r.uniform(0, 2 * math.pi))
        rho = np.sqrt(du * du + dv * dv) / (rr * np.maximum(rth, 0.3))
        inside = np.clip(1 - rho * rho, 0, 1)
        prof = inside ** 2
        soft = smoothstep((1 - rho) / 0.15)
        face.A[si, sj] *= 1 - dark * soft
        face.KS[si, sj] *= 1 - ks * soft
        face.Hgt[si, sj] += hgt * prof
        if halo:
            hal = np.exp(-np.maximum(rho - 1, 0) ** 2 / 2.0) * (rho > 1)
            face.A[si, sj] *= 1 - halo * hal

    def draw_scratch(self, face, c, a, length, width, val, ksr, curv):
        r = self.rng
        s = face.s
        w = face.window(c[0], c[1], length / 2 + 1)
        if w is None:
            return
        si, sj, U, V = w
        du, dv = U - c[0], V - c[1]
        ca, sa = math.cos(a), math.sin(a)
        along = du * ca + dv * sa
        across = -du * sa + dv * ca
        if curv != 0:                          # circular arc through c, tangent to a
            rho = 1.0 / curv
            dist = np.abs(np.sqrt(along ** 2 + (across - rho) ** 2) - abs(rho))
            along = np.arctan2(along, np.sign(rho) * (rho - across)) * abs(rho)
        else:
            dist = np.abs(across)
        if width >= s:
            cov = np.clip((width / 2 + s / 2 - dist) / s, 0, 1)
        else:
            cov = (width / s) * np.clip(1 - dist / s, 0, 1)
        taper = smoothstep((length / 2 - np.abs(along)) / (0.15 * length + 0.2))
        var = 0.6 + 0.4 * np.sin(along * r.uniform(0.1, 0.8) + r.uniform(0, 6.3))
        cov = cov * taper * var
        A = face.A[si, sj]
        face.A[si, sj] = A + cov * (val - A)
        face.KS[si, sj] *= 1 - ksr * cov

    def draw_smudge(self, face, c, fingerprint):
        r = self.rng
        s = face.s
        a, b = r.uniform(5.0, 9.0), r.uniform(7.0, 12.0)
        w = face.window(c[0], c[1], b * 1.3)
        if w is None:
            return
        si, sj, U, V = w
        th = r.uniform(0, math.pi)
        du, dv = U - c[0], V - c[1]
        x = du * math.cos(th) + dv * math.sin(th)
        y = -du * math.sin(th) + dv * math.cos(th)
        e = np.sqrt((x / a) ** 2 + (y / b) ** 2)
        h, ww = si.stop - si.start, sj.stop - sj.start
        mask = smoothstep((1 - e) * 3 + 0.5 * noise2(r, h, ww, 2.0 / s))
        if fingerprint:
            pitch = r.uniform(0.45, 0.6)
            ridges = 0.5 + 0.5 * np.sin(2 * math.pi * (e * (a + b) / 2 + 0.6 * noise2(r, h, ww, 3.0 / s)) / pitch)
            mask = mask * (0.4 + 0.6 * ridges)
        st = r.uniform(0.3, 0.9)
        face.HZ[si, sj] += st * mask
        face.KS[si, sj] *= 1 - 0.5 * st * mask
        face.A[si, sj] *= 1 + 0.05 * st * mask

    def draw_groove(self, face, gr, gw, depth):
        w = face.window(0.0, 0.0, gr + gw)
        si, sj, U, V = w
        rho = np.sqrt(U * U + V * V)
        d = np.abs(rho - gr) / (gw / 2)
        prof = smoothstep((1 - d) / 0.35)
        face.Hgt[si, sj] -= depth * prof
        face.A[si, sj] *= 1 - 0.15 * prof

    def draw_step(self, face, rs, h):
        w = face.window(0.0, 0.0, face.nt * face.s)
        si, sj, U, V = w
        rho = np.sqrt(U * U + V * V)
        face.Hgt[si, sj] -= h * smoothstep((rho - rs) / 0.3)

    def draw_text(self, face, c, hch, nch):
        r = self.rng
        s = face.s
        a = r.uniform(0, 2 * math.pi)
        if self.kind == "flange":
            a = math.atan2(c[1], c[0]) + math.pi / 2
        ca, sa = math.cos(a), math.sin(a)
        wch = hch * 0.6
        total = nch * wch * 1.3
        sw = r.uniform(0.25, 0.45)
        dark = r.uniform(0.3, 0.8)
        w = face.window(c[0], c[1], total / 2 + hch)
        if w is None:
            return
        si, sj, U, V = w
        du, dv = U - c[0], V - c[1]
        x = du * ca + dv * sa + total / 2
        y = -du * sa + dv * ca + hch / 2
        cov = np.zeros(np.broadcast(x, y).shape, F32)
        for k in range(nch):
            x0 = k * wch * 1.3
            nodes = [(x0 + wch * i / 2, hch * j / 4) for i in range(3) for j in range(5)]
            for _ in range(int(r.integers(2, 5))):
                p0 = nodes[int(r.integers(len(nodes)))]
                p1 = nodes[int(r.integers(len(nodes)))]
                if p0 == p1:
                    continue
                ex, ey = p1[0] - p0[0], p1[1] - p0[1]
                L2 = ex * ex + ey * ey
                tt = np.clip(((x - p0[0]) * ex + (y - p0[1]) * ey) / L2, 0, 1)
                dd = np.sqrt((x - p0[0] - tt * ex) ** 2 + (y - p0[1] - tt * ey) ** 2)
                cov = np.maximum(cov, np.clip((sw / 2 + s / 2 - dd) / s, 0, 1))
        face.A[si, sj] *= 1 - dark * cov
        face.KS[si, sj] *= 1 - 0.8 * cov

    # -------------------------------------------------------------- plate
    def build_plate(self, P, Nn):
        r = self.rng
        Rm = self.Rmark
        groups = {}
        for i in range(len(P)):
            key = (tuple(np.round(Nn[i], 3)), round(float(Nn[i] @ P[i]) / 0.5))
            groups.setdefault(key, []).append(i)
        self.casters = []
        self.faces = []
        footprints = []
        zmin = P[:, 2].min()
        z_base = zmin - r.uniform(8.0, 25.0)
        for key, ids in sorted(groups.items(), key=lambda kv: -len(kv[1])):
            n = Nn[ids[0]]
            uax = np.array([1.0, 0, 0]) - n[0] * n
            if np.linalg.norm(uax) < 0.3:
                uax = np.array([0, 1.0, 0]) - n[1] * n
            uax /= np.linalg.norm(uax)
            vax = np.cross(n, uax)
            o = P[ids].mean(0)
            uv = np.array([[(P[i] - o) @ uax, (P[i] - o) @ vax] for i in ids])
            others = [j for j in range(len(P)) if j not in ids]
            margin = r.uniform(8.0, 25.0) + Rm
            pts = list(uv)
            span = max(np.ptp(uv[:, 0]) if len(uv) > 1 else 0, np.ptp(uv[:, 1]) if len(uv) > 1 else 0, 20.0)
            for _ in range(int(r.integers(0, 4))):
                pts.append(uv.mean(0) + r.uniform(-0.6, 0.6, 2) * span)
            hull = convex_hull(pts)
            for _ in range(30):
                poly = convex_hull([p + margin * np.array([math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)])
                                    for p in hull for k in range(8)] if len(hull) else [[0, 0]])
                if not others:
                    break
                q = np.array([[(P[j] - o) @ uax, (P[j] - o) @ vax] for j in others])
                if np.all(point_poly_dist(q, poly) > Rm + 4.0):
                    break
                margin *= 0.8
                if margin < Rm + 2.0:
                    hull = convex_hull(uv)
                    margin = Rm + 2.0
            poly = np.array(poly, float)
            # ensure all own marks are well inside
            fin = str(r.choice(["brushed", "milled", "blasted", "painted"], p=[0.35, 0.3, 0.2, 0.15]))
            mat = self.metal_mat(fin)
            ext = float(np.abs(poly).max()) + 2
            face = Face(o, uax, vax, n, ext, self.tex_s, r, fin, mat)
            face.dir = r.uniform(0, math.pi)
            if fin == "milled":
                a = r.uniform(0, 2 * math.pi)
                dcen = r.uniform(40.0, 120.0) + ext
                face.centre = (dcen * math.cos(a), dcen * math.sin(a))
                self.make_rings(face, dcen + 2 * ext)
            elif fin == "brushed":
                self.add_brush(face)
            # prism: extrude along -n down below the base plate
            depth = (o[2] - z_base) / max(n[2], 0.2) + 5.0
            Npl = [n]
            dpl = [float(n @ o)]
            m = len(poly)
            verts = []
            for k in range(m):
                a3 = o + poly[k, 0] * uax + poly[k, 1] * vax
                b3 = o + poly[(k + 1) % m, 0] * uax + poly[(k + 1) % m, 1] * vax
                sn = np.cross(b3 - a3, n)
                sn /= np.linalg.norm(sn)
                Npl.append(sn)
                dpl.append(float(sn @ a3))
                verts += [a3, a3 - depth * n]
            Npl.append(-n)
            dpl.append(float(-(n @ o) + depth))
            keep = [(uv[k, 0], uv[k, 1], Rm) for k in range(len(ids))]
            self.face_poly = poly
            # drilled holes
            forbid = []
            for _ in range(int(r.integers(0, 5))):
                rh = r.uniform(2.0, 7.0)
                c = self.free_spot(face, keep, forbid, rh + Rm + 2.0, poly.min(0), poly.max(0), None)
                if c is None:
                    continue
                face.holes.append((c[0], c[1], rh, r.uniform(4.0, 20.0), False, r.uniform(0.2, 0.8)))
                face.chamfers.append((c[0], c[1], rh, face.holes[-1][5], -1))
                forbid.append((c[0], c[1], rh))
            self.add_surface_features(face, keep, forbid, 0, 0, None, poly.min(0), poly.max(0))
            face.finalize()
            solid = PrismSolid(Npl, dpl, verts, face=face,
                               mat_side=dict(rho_d=r.uniform(0.1, 0.3), rho_s=r.uniform(0.1, 0.5),
                                             alpha=r.uniform(0.1, 0.35)), name="face")
            self.solids.append(solid)
            self.faces.append(face)
            self.add_marks(face, ids, P, Nn, solid)
            footprints += [v[:2] for v in verts]
        self.face_poly = None
        # base plate
        hull = convex_hull(footprints)
        marg = r.uniform(10.0, 40.0)
        base = convex_hull([p + marg * np.array([math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)])
                            for p in hull for k in range(8)])
        N, d, verts = prism_from_polygon(base, z_base - 20.0, z_base)
        fin = str(r.choice(["blasted", "painted", "brushed"]))
        ext = float(np.abs(base).max()) + 2
        bface = Face([0, 0, z_base], [1, 0, 0], [0, 1, 0], [0, 0, 1], ext, max(self.tex_s, 0.15), r, fin,
                     self.metal_mat(fin))
        bface.dir = r.uniform(0, math.pi)
        if fin == "brushed":
            self.add_brush(bface)
        bface.finalize()
        self.solids.append(PrismSolid(N, d, verts, face=bface, mat_side=self.plain_mat(), name="base"))
        self.faces.append(bface)
        self.wall_mat = dict(rho_d=r.uniform(0.04, 0.18), rho_s=r.uniform(0.02, 0.15), alpha=0.3,
                             soot=r.uniform(5.0, 30.0))
        # a few bolts on the base plate, clear of the faces
        for _ in range(int(r.integers(0, 7))):
            R_h = r.uniform(3.0, 6.0)
            rw = R_h * r.uniform(1.5, 1.85)
            for _ in range(30):
                c = r.uniform(base.min(0), base.max(0))
                if point_poly_dist(c[None], base)[0] < -(rw + 3) and point_poly_dist(c[None], hull)[0] > rw + 3:
                    self.add_bolt(float(c[0]), float(c[1]), z_base, R_h, rw)
                    break
        self.flange_geom = None

    def add_brush(self, face):
        r = self.rng
        nt = face.nt
        big = int(nt * 1.45) + 4
        g = r.standard_normal((max(4, int(big * face.s / r.uniform(6.0, 25.0))),
                               max(4, int(big * face.s / r.uniform(0.15, 0.4))))).astype(F32)
        img = Image.fromarray(g, mode="F").resize((big, big), RESAMPLE.BILINEAR)
        img = img.rotate(math.degrees(face.dir), resample=RESAMPLE.BILINEAR)
        a = np.asarray(img, F32)
        o = (big - nt) // 2
        a = a[o:o + nt, o:o + nt]
        a = a / (a.std() + 1e-6)
        face.A *= 1 + r.uniform(0.02, 0.07) * a
        face.KS *= 1 + r.uniform(0.05, 0.2) * a

    # -------------------------------------------------------------- background, lights
    def build_background(self):
        r = self.rng
        zlow = min(s.bbox[0, 2] for s in self.solids if s.name != "pipe")
        self.z_bg = zlow - r.uniform(120.0, 600.0)
        n = 600
        self.bg_s = 2.5
        A = r.uniform(0.01, 0.07) * (1 + 0.5 * fractal(r, n, n, 40, 3))
        SP = np.zeros((n, n), F32)
        for _ in range(int(r.integers(2, 9))):
            cx, cy = r.uniform(-400, 400, 2)
            w, h = r.uniform(20, 300, 2)
            a = r.uniform(0, math.pi)
            X = (np.arange(n) - n / 2)[None, :] * self.bg_s - cx
            Y = (np.arange(n) - n / 2)[:, None] * self.bg_s - cy
            x = X * math.cos(a) + Y * math.sin(a)
            y = -X * math.sin(a) + Y * math.cos(a)
            m = smoothstep((w / 2 - np.abs(x)) / 3) * smoothstep((h / 2 - np.abs(y)) / 3)
            alb = math.exp(r.uniform(math.log(0.02), math.log(0.25)))
            A = A * (1 - m) + m * alb * (1 + 0.1 * fractal(r, n, n, 20, 2))
            SP = SP * (1 - m) + m * r.uniform(0, 0.5)
        self.bg_tex = np.stack([np.maximum(A, 0.005).astype(F32), SP.astype(F32)])

    def build_lights(self):
        r = self.rng
        z0 = self.z0
        lights = []
        n_l = 2 if r.uniform() < 0.3 else 1
        for k in range(n_l):
            if k == 0:
                if self.appearance == "bright":
                    off = r.uniform(10.0, 30.0)
                else:
                    off = r.uniform(25.0, 90.0)
                inten = 1.0
            else:
                off = r.uniform(60.0, 160.0)
                inten = r.uniform(0.2, 0.8)
            a = r.uniform(0, 2 * math.pi)
            lc = np.array([off * math.cos(a), off * math.sin(a), r.uniform(-20.0, 10.0)])
            aim = self.tvec + np.array([r.normal(0, 0.12 * z0), r.normal(0, 0.12 * z0), 0.0])
            axis = normalize(aim - lc)
            half = math.radians(r.uniform(12.0, 35.0))
            m = math.log(0.5) / math.log(math.cos(half))
            lights.append(dict(pos=self.R.T @ (lc - self.tvec), axis=self.R.T @ axis,
                               I=inten * z0 * z0, m=m, cam=lc))
        self.lights = lights
        self.E_amb = r.uniform(0.01, 0.08)
        # large soft shadow of a tool part across the face (object xy, main light only)
        self.tool_shadow = None
        if r.uniform() < 0.2:
            a = r.uniform(0, 2 * math.pi)
            ext = 60.0 if self.flange_geom is None else self.flange_geom["R_o"]
            self.tool_shadow = dict(n=np.array([math.cos(a), math.sin(a)]), d=r.uniform(-0.6, 0.8) * ext,
                                    pen=r.uniform(2.0, 15.0), tau=r.uniform(0.05, 0.4),
                                    band=r.uniform(15.0, 60.0) if r.uniform() < 0.5 else None)

    # ---------------------------------------------------------------- tracing
    def solid_window(self, solid, Hs, Ws):
        b = solid.bbox
        corners = np.array([[b[i, 0], b[j, 1], b[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        Pc = self.obj_to_cam(corners)
        u, v, ok = self.cam.project(Pc)
        if not ok.all():
            return 0, Hs, 0, Ws
        S = self.S
        c0 = int(math.floor((u.min() + 0.5) * S)) - 3
        c1 = int(math.ceil((u.max() + 0.5) * S)) + 3
        r0 = int(math.floor((v.min() + 0.5) * S)) - 3
        r1 = int(math.ceil((v.max() + 0.5) * S)) + 3
        return max(r0, 0), min(r1, Hs), max(c0, 0), min(c1, Ws)

    def trace(self, O, D, grid=None):
        n = D.shape[0]
        tb = np.full(n, np.inf)
        sid = np.full(n, -1, np.int16)
        part = np.zeros(n, np.int8)
        aux = np.zeros(n, np.int16)
        for k, s in enumerate(self.solids):
            if grid is not None:
                Hs, Ws = grid
                r0, r1, c0, c1 = self.solid_window(s, Hs, Ws)
                if r1 <= r0 or c1 <= c0:
                    continue
                if (r1 - r0) * (c1 - c0) == n:
                    idx = None
                else:
                    idx = (np.arange(r0, r1)[:, None] * Ws + np.arange(c0, c1)[None, :]).ravel()
            else:
                idx = None
            chunks = [idx] if idx is not None else [None]
            if idx is None:
                chunks = [np.arange(a, min(a + 400000, n)) for a in range(0, n, 400000)]
            elif len(idx) > 400000:
                chunks = [idx[a:a + 400000] for a in range(0, len(idx), 400000)]
            for ch in chunks:
                Oc = O if O.ndim == 1 else O[ch]
                t, p, a = s.intersect(Oc, D[ch])
                if getattr(s, "hidden_top", False):
                    p = np.where(p == TOP, 0, p)
                    t = np.where(p == 0, np.inf, t)
                better = t < tb[ch]
                if better.any():
                    sel = ch[better]
                    tb[sel] = t[better]
                    sid[sel] = k
                    part[sel] = p[better]
                    aux[sel] = a[better]
        return tb, sid, part, aux

    # ---------------------------------------------------------------- shading
    def light_terms(self, P, N):
        out = []
        for li in self.lights:
            Lv = li["pos"].astype(F32) - P
            d2 = np.maximum(dot(Lv, Lv), 1e-6)
            Ld = Lv / np.sqrt(d2)[:, None]
            nl = dot(N, Ld)
            beam = np.maximum(-(Ld @ li["axis"].astype(F32)), 0) ** li["m"]
            En = li["I"] * beam / d2
            out.append((Ld, nl, En))
        return out

    def shade(self, P, N, V, mat, lt, vis=None, X=None, Y=None, amb=1.0, retro=None):
        A = mat.get("A", 1.0)
        rho_d = mat["rho_d"]
        nv = np.clip(dot(N, V), 1e-3, 1)
        L = np.zeros(P.shape[0], F32)
        for k, (Ld, nl, En) in enumerate(lt):
            nlc = np.clip(nl, 0, 1)
            E = En * nlc
            if vis is not None and vis[k] is not None:
                E = E * vis[k]
            h = normalize(Ld + V)
            nh = np.clip(dot(N, h), 1e-3, 1)
            norm = 1.0 / (4 * math.pi * np.sqrt(np.maximum(np.clip(nl, 1e-3, 1) * nv, 0.01)))
            f = rho_d * A / math.pi
            if X is not None:
                hx, hy = dot(h, X), dot(h, Y)
                ax, ay = mat["ax"], mat["ay"]
                f = f + mat["rho_s"] * mat["KS"] * np.exp(-((hx / ax) ** 2 + (hy / ay) ** 2) / (nh * nh)) \
                    * norm / (ax * ay)
            tan2 = (1 - nh * nh) / (nh * nh)
            for (rho, al) in mat.get("iso", ()):
                f = f + rho * np.exp(-tan2 / (al * al)) * norm / (al * al)
            L += (E * f).astype(F32)
            if retro is not None:
                cos_e = np.clip(nl, 0, 1)
                obs = np.arccos(np.clip(dot(Ld, V), -1, 1))
                g = np.exp(-(obs ** 2 - self.obs_typ ** 2) / self.obs0 ** 2)
                g = np.clip(g, 0, 3)
                rr = retro * En * cos_e ** 0.7 * g
                if vis is not None and vis[k] is not None:
                    rr = rr * vis[k]
                L += rr.astype(F32)
        L += np.asarray(self.E_amb * self.lights[0]["I"] / self.z0 ** 2 * rho_d * A / math.pi * amb, dtype=F32)
        return L

    def tool_shadow_factor(self, P):
        ts = self.tool_shadow
        if ts is None:
            return None
        sd = P[:, 0] * ts["n"][0] + P[:, 1] * ts["n"][1] - ts["d"]
        if ts["band"] is not None:
            sd = ts["band"] / 2 - np.abs(sd)
        m = smoothstep(sd / ts["pen"] + 0.5)
        return (1 - (1 - ts["tau"]) * m).astype(F32)

    def cast_shadows(self, P, N):
        """Visibility of the main light from points P (shadows of bolts / other solids)."""
        vis = np.ones(P.shape[0], F32)
        li = self.lights[0]
        casters = self.casters if self.kind == "flange" else self.solids
        if not casters:
            return vis
        O = P.astype(float) + 0.02 * N.astype(float)
        if self.kind == "flange":
            g = self.flange_geom
            rr = np.hypot(P[:, 0], P[:, 1])
            cand0 = np.nonzero(np.abs(rr - g["Rbc"]) < g["R_h"] * 2 + 30)[0]
        else:
            cand0 = np.arange(P.shape[0])
        if len(cand0) == 0:
            return vis
        Oc = O[cand0]
        Dl = li["pos"][None, :] - Oc
        dist = np.linalg.norm(Dl, axis=1)
        Dl = Dl / dist[:, None]
        for s in casters:
            c, rad = s.sphere
            Q = c[None, :] - Oc
            proj = dot(Q, Dl)
            d2 = dot(Q, Q) - proj * proj
            cand = np.nonzero((proj > -rad) & (d2 < rad * rad))[0]
            for a0 in range(0, len(cand), 300000):
                cc = cand[a0:a0 + 300000]
                t, p, a = s.intersect(Oc[cc], Dl[cc])
                blocked = (t < dist[cc]) & (t > 0.01)
                vis[cand0[cc[blocked]]] = 0.0
        return vis

    def face_material(self, face, P):
        uu, vv = face.to_uv(P.astype(float))
        uu = uu.astype(F32)
        vv = vv.astype(F32)
        A, KS, HZ, gx, gy = face.sample(uu, vv)
        u, v, n = face.u.astype(F32), face.v.astype(F32), face.n.astype(F32)
        N = normalize(n[None, :] - gx[:, None] * u[None, :] - gy[:, None] * v[None, :])
        if face.finish in ("turned", "milled"):
            ru, rv = uu - face.centre[0], vv - face.centre[1]
            rr = np.sqrt(ru * ru + rv * rv) + 1e-6
            if face.ring is not None:
                rg, ra, rs = face.ring
                A = A * (1 + np.interp(rr, rg, ra).astype(F32))
                KS = KS * np.maximum(1 + np.interp(rr, rg, rs).astype(F32), 0.05)
            Xd = (ru / rr)[:, None] * u[None, :] + (rv / rr)[:, None] * v[None, :]
        elif face.finish == "brushed":
            ca, sa = math.cos(face.dir + math.pi / 2), math.sin(face.dir + math.pi / 2)
            Xd = np.broadcast_to((ca * u + sa * v)[None, :], N.shape)
        else:
            Xd = np.broadcast_to(u[None, :], N.shape)
        X = normalize(Xd - dot(Xd, N)[:, None] * N)
        Y = np.cross(N, X)
        cham = np.zeros(P.shape[0], bool)
        for (cu, cv, rad, w, sgn) in face.chamfers:
            du, dv = uu - cu, vv - cv
            rho = np.sqrt(du * du + dv * dv) + 1e-6
            sel = (rho < rad) & (rho > rad - w) if sgn > 0 else (rho > rad) & (rho < rad + w)
            if not sel.any():
                continue
            radial = (du[sel] / rho[sel])[:, None] * u + (dv[sel] / rho[sel])[:, None] * v
            N[sel] = normalize(n[None, :] + sgn * radial)
            cham |= sel
        if cham.any():
            X[cham] = normalize(np.cross(N[cham], n[None, :]) + 1e-6)
            Y[cham] = np.cross(N[cham], X[cham])
        m = face.mat
        KS = KS * (1 - 0.6 * HZ)
        KS = np.where(cham, 0.35 * KS, KS)
        iso = [(m["rho_b"], m["alpha_b"]), (m["rho_h"] * HZ + 0.15 * cham, 0.22)]
        return dict(A=A, KS=KS, HZ=HZ, rho_d=m["rho_d"], rho_s=m["rho_s"], ax=m["ax"], ay=m["ay"],
                    iso=iso, N=N, X=X, Y=Y, uu=uu, vv=vv)

    def mark_material(self, mk, mat):
        """Material of a face with mark mk applied (arrays restricted to the mark window)."""
        p = mk.prm
        R = mk.R * p["rscale"]
        du, dv = mat["uu"] - mk.cu, mat["vv"] - mk.cv
        rho = np.sqrt(du * du + dv * dv)
        wx, wy, ph = p["waves"]
        bl = np.zeros_like(rho)
        for k in range(len(wx)):
            bl += np.sin(wx[k] * du + wy[k] * dv + ph[k])
        bl /= math.sqrt(len(wx) / 2)
        out = dict(mat)
        out["iso"] = list(mat["iso"])
        e = p["edge"]
        wedge = 1 - smoothstep((rho - (R - e / 2)) / e)
        if self.appearance == "dark":
            g = p["grad"]
            w = wedge * (1 - g + g * np.minimum(rho / R, 1.0) ** 2)
            w = w * (1 + p["blotch"] * bl)
            if p["wear"]:
                th = p["wear_dir"]
                x = (du * math.cos(th) + dv * math.sin(th)) / R
                w = w * (1 - p["wear_amt"] * smoothstep((x - p["wear_off"]) / 0.4 + 0.5))
            w = np.clip(w, 0, 1).astype(F32)
            # the engraved oxide darkens every reflection component by cd; the
            # machined-finish (anisotropic) glint is destroyed even more (cs)
            keep = 1 - p["cd"] * w
            out["A"] = mat["A"] * keep
            out["KS"] = mat["KS"] * (1 - max(p["cd"], p["cs"]) * w)
            out["HZ"] = mat["HZ"] * (1 - w)
            out["iso"] = [(a * keep, b) for (a, b) in mat["iso"]]
            out["iso"].append((p["rho_m"] * w, 0.4))
            if p["burr"]:
                bw = p["burr_w"]
                ring = np.exp(-((rho - (R + bw / 2)) / (bw / 2)) ** 2)
                out["A"] = out["A"] * (1 + p["burr_a"] * ring)
                out["iso"].append((p["burr_s"] * ring, 0.2))
            return out, None
        # retro-reflective dot
        w = wedge * (1 + p["blotch"] * bl)
        if p["dirt"]:
            th = p["dirt_dir"]
            x = (du * math.cos(th) + dv * math.sin(th)) / R
            w = w * (1 - p["dirt_amt"] * smoothstep(x * 1.5))
        w = np.clip(w, 0, 1.2).astype(F32)
        cover = np.clip(wedge, 0, 1)
        film = cover
        if p["ring"]:
            ring = 1 - smoothstep((rho - R * p["ring_out"]) / 0.1 + 0.5)
            film = np.maximum(cover, ring)
        out["A"] = mat["A"] * (1 - film) + film * 0.04
        out["KS"] = mat["KS"] * (1 - film)
        out["HZ"] = mat["HZ"] * (1 - film)
        out["iso"] = [(a * (1 - film), b) for (a, b) in mat["iso"]]
        out["iso"].append((0.04 * film, 0.08))
        K_r = p["ratio"] * mk.face.mat["rho_d"] / math.pi
        return out, (K_r * w).astype(F32)

    def shade_primary(self):
        """Trace and shade all sub-pixels; returns per-pixel radiance, depth, mark deltas."""
        cam, S = self.cam, self.S
        Hs, Ws = cam.H * S, cam.W * S
        d_sub, _ = camera_rays(cam, S)
        D = self.cam_to_obj_dir(d_sub)
        O = self.C
        t, sid, part, aux = self.trace(O, D, grid=(Hs, Ws))
        self.hit_sid, self.hit_part = sid, part
        n = D.shape[0]
        L = np.zeros(n, F32)
        zc = np.zeros(n, F32)
        hit = np.isfinite(t)
        # background plane
        miss = np.nonzero(~hit)[0]
        if len(miss):
            dz = D[miss, 2]
            tbg = np.where(dz < -1e-9, (self.z_bg - O[2]) / np.minimum(dz, -1e-9), 1e6)
            t[miss] = np.minimum(tbg, 1e6)
        P = (O[None, :] + t[:, None] * D).astype(F32)
        zc[:] = (t * d_sub[:, 2]).astype(F32)
        V = normalize(self.C.astype(F32)[None, :] - P) if True else None
        if len(miss):
            Pm = P[miss]
            Nm = np.broadcast_to(np.array([0, 0, 1], F32), Pm.shape)
            x = np.clip(Pm[:, 0] / self.bg_s + 300, 0, 598.999)
            y = np.clip(Pm[:, 1] / self.bg_s + 300, 0, 598.999)
            j, i = x.astype(int), y.astype(int)
            A, SP = self.bg_tex[:, i, j]
            lt = self.light_terms(Pm, Nm)
            L[miss] = self.shade(Pm, Nm, V[miss], dict(A=A, rho_d=1.0, iso=[(SP, 0.25)]), lt)
        self.face_cache = {}
        for k, s in enumerate(self.solids):
            mine = sid == k
            if not mine.any():
                continue
            # top face
            sel = np.nonzero(mine & (part == TOP))[0]
            if len(sel):
                Ps, Vs = P[sel], V[sel]
                if s.face is not None:
                    mat = self.face_material(s.face, Ps)
                    N = mat["N"]
                    lt = self.light_terms(Ps, N)
                    vis = [self.combine_vis(self.tool_shadow_factor(Ps), self.cast_shadows(Ps, N))] + \
                        [None] * (len(lt) - 1)
                    L[sel] = self.shade(Ps, N, Vs, mat, lt, vis, X=mat["X"], Y=mat["Y"])
                    self.face_cache[k] = (sel, mat, lt, vis)
                else:
                    m = s.mat_top
                    N = np.broadcast_to(np.array([0, 0, 1], F32), Ps.shape)
                    A = np.ones(len(sel), F32)
                    if "socket" in m:
                        x, y, rs, a0 = m["socket"]
                        ang = np.arctan2(Ps[:, 1] - y, Ps[:, 0] - x) - a0
                        ang = np.mod(ang, math.pi / 3) - math.pi / 6
                        rr = np.hypot(Ps[:, 0] - x, Ps[:, 1] - y) * np.cos(ang) / math.cos(math.pi / 6)
                        A = np.where(rr < rs, 0.08, 1.0).astype(F32)
                    lt = self.light_terms(Ps, N)
                    vis = [self.combine_vis(self.tool_shadow_factor(Ps), self.cast_shadows(Ps, N))] + \
                        [None] * (len(lt) - 1)
                    iso = [(m["rho_s"] * A, m["alpha"])]
                    L[sel] = self.shade(Ps, N, Vs, dict(A=A, rho_d=m["rho_d"], iso=iso), lt, vis)
            # sides
            sel = np.nonzero(mine & (part == SIDE))[0]
            if len(sel):
                Ps = P[sel]
                N = s.side_normal(Ps, aux[sel]).astype(F32)
                m = s.mat_side
                lt = self.light_terms(Ps, N)
                vis = [self.tool_shadow_factor(Ps)] + [None] * (len(lt) - 1)
                L[sel] = self.shade(Ps, N, V[sel], dict(rho_d=m["rho_d"], iso=[(m["rho_s"], m["alpha"])]),
                                    lt, vis)
            # pocket walls and bottoms
            for pk in (WALL, BOTTOM):
                sel = np.nonzero(mine & (part == pk))[0]
                if not len(sel):
                    continue
                face = s.face
                Ps = P[sel]
                hk = aux[sel]
                N = np.zeros_like(Ps)
                visl = np.zeros(len(sel), F32)
                depth = np.zeros(len(sel), F32)
                for hi in np.unique(hk):
                    cu, cv, r, dep, thr, _ = face.holes[int(hi)]
                    q = hk == hi
                    c3 = face.point(cu, cv).astype(F32)
                    w = Ps[q] - c3
                    h = dot(w, face.n.astype(F32))
                    depth[q] = -h
                    if pk == WALL:
                        radial = w - h[:, None] * face.n.astype(F32)
                        N[q] = -normalize(radial)
                    else:
                        N[q] = face.n.astype(F32)
                    # does the segment to the light pass through the opening?
                    Lp = self.lights[0]["pos"].astype(F32)
                    seg = Lp - Ps[q]
                    sn = dot(seg, face.n.astype(F32))
                    sfrac = np.where(np.abs(sn) > 1e-6, -h / np.where(np.abs(sn) > 1e-6, sn, 1), 0)
                    X = Ps[q] + sfrac[:, None] * seg - c3
                    visl[q] = (dot(X, X) < r * r).astype(F32)
                wm = self.wall_mat
                soot = np.exp(-depth / wm["soot"]).astype(F32)
                lt = self.light_terms(Ps, N)
                vis = [visl] + [visl] * (len(lt) - 1)
                L[sel] = self.shade(Ps, N, V[sel], dict(A=soot, rho_d=wm["rho_d"],
                                                        iso=[(wm["rho_s"] * soot, wm["alpha"])]),
                                    lt, vis, amb=0.3 * soot)
        self.Lsub = L
        self.zsub = zc
        self.P_sub = P
        return L

    @staticmethod
    def combine_vis(a, b):
        if a is None:
            return b
        return a * b

    def mark_deltas(self):
        """Per mark: pixel window and the radiance change the mark makes there."""
        cam, S = self.cam, self.S
        Ws = cam.W * S
        self.deltas = []
        for mk in self.marks:
            k = self.solids.index(mk.solid)
            if k not in self.face_cache:
                self.deltas.append(None)
                continue
            sel, mat, lt, vis = self.face_cache[k]
            ext = mk.R * (mk.prm.get("ring_out", 1.0) if mk.prm.get("ring") else 1.0) + 0.8
            du, dv = mat["uu"] - mk.cu, mat["vv"] - mk.cv
            q = np.nonzero(du * du + dv * dv < ext * ext)[0]
            if len(q) == 0:
                self.deltas.append(None)
                continue
            sub = {kk: (vv[q] if isinstance(vv, np.ndarray) and vv.shape[:1] == du.shape else vv)
                   for kk, vv in mat.items()}
            sub["iso"] = [(a[q] if isinstance(a, np.ndarray) else a, b) for (a, b) in mat["iso"]]
            m2, retro = self.mark_material(mk, sub)
            Ps = self.P_sub[sel[q]]
            V = normalize(self.C.astype(F32)[None, :] - Ps)
            lt2 = [(Ld[q], nl[q], En[q]) for (Ld, nl, En) in lt]
            vis2 = [v[q] if v is not None else None for v in vis]
            Lm = self.shade(Ps, sub["N"], V, m2, lt2, vis2, X=sub["X"], Y=sub["Y"], retro=retro)
            d = Lm - self.Lsub[sel[q]]
            flat = sel[q]
            rows, cols = flat // Ws, flat % Ws
            pr, pc = rows // S, cols // S
            r0, c0 = pr.min(), pc.min()
            h, w = pr.max() - r0 + 1, pc.max() - c0 + 1
            acc = np.zeros((h, w), F32)
            np.add.at(acc, (pr - r0, pc - c0), d / (S * S))
            self.deltas.append((r0, c0, acc))

    def pixel_maps(self):
        cam, S = self.cam, self.S
        H, W = cam.H, cam.W
        L = self.Lsub.reshape(H, S, W, S).mean(axis=(1, 3))
        z = self.zsub.reshape(H, S, W, S).mean(axis=(1, 3))
        self.L0 = L.astype(np.float64)
        self.zpix = z.astype(np.float64)
        faced = np.array([s.face is not None and not getattr(s, "hidden_top", False) for s in self.solids] + [False])
        onp = faced[self.hit_sid] & (self.hit_part == TOP)
        self.part_frac = onp.astype(F32).reshape(H, S, W, S).mean(axis=(1, 3))
        # fraction of each pixel's sub-samples on the top face of each marked solid
        self.face_frac = {}
        for mk in self.marks:
            k = self.solids.index(mk.solid)
            if k in self.face_frac:
                continue
            on = ((self.hit_sid == k) & (self.hit_part == TOP)).astype(F32)
            self.face_frac[k] = on.reshape(H, S, W, S).mean(axis=(1, 3))

    def compose(self, scales):
        L = self.L0.copy()
        for k, d in enumerate(self.deltas):
            if d is None:
                continue
            r0, c0, acc = d
            h, w = acc.shape
            base = self.L0[r0:r0 + h, c0:c0 + w]
            new = L[r0:r0 + h, c0:c0 + w] + scales[k] * acc
            if self.appearance == "dark":
                new = np.maximum(new, 0.08 * base)
            L[r0:r0 + h, c0:c0 + w] = new
        return L

    # ---------------------------------------------------------------- occluder
    def build_occluder(self, labels_geom):
        r = self.rng
        cam = self.cam
        self.occ = None
        cands = [g for g in labels_geom if g["in_frame"]]
        if r.uniform() >= self.occlusion or not cands:
            return
        tgt = cands[int(r.integers(len(cands)))]
        M = np.array([tgt["x"], tgt["y"]])
        rm = max(tgt["r_px"], 2.0)
        th = r.uniform(0, 2 * math.pi)
        nrm = np.array([math.cos(th), math.sin(th)])
        cable = r.uniform() < 0.55
        rad = math.exp(r.uniform(math.log(300.0), math.log(3000.0)))
        if cable:
            w = r.uniform(12.0, 60.0)
            delta = r.uniform(-(w / 2 + 1.5 * rm), w / 2 + 1.5 * rm)
            centre = M + (delta + rad) * nrm
            occ = dict(kind="cable", c=centre, rad=rad, w=w)
        else:
            delta = r.uniform(-1.5 * rm, 1.5 * rm)
            # tool body is the disc ||p - c|| < rad; edge passes at M + delta * nrm
            centre = M + (delta - rad) * nrm
            occ = dict(kind="tool", c=centre, rad=rad)
        occ["albedo"] = math.exp(r.uniform(math.log(0.03), math.log(0.7)))
        occ["light"] = math.exp(r.uniform(math.log(0.3), math.log(6.0)))
        occ["spec"] = r.uniform(0.0, 1.5)
        occ["s0"] = r.uniform(-0.6, 0.6)
        occ["edge_bright"] = r.uniform(0.0, 2.0)
        occ["z"] = r.uniform(40.0, 150.0)
        occ["grad"] = r.uniform(-0.5, 0.5, 2)
        self.occ = occ

    def occ_sd(self, x, y):
        o = self.occ
        d = np.hypot(x - o["c"][0], y - o["c"][1])
        if o["kind"] == "cable":
            return np.abs(d - o["rad"]) - o["w"] / 2
        return d - o["rad"]

    def occluder_maps(self):
        cam = self.cam
        o = self.occ
        yy, xx = np.mgrid[0:cam.H, 0:cam.W].astype(float)
        sd = self.occ_sd(xx, yy)
        alpha = np.clip(0.5 - sd, 0, 1)
        d = np.hypot(xx - o["c"][0], yy - o["c"][1])
        level = float(np.median(self.L0[self.L0 > 0])) if np.any(self.L0 > 0) else 1.0
        if o["kind"] == "cable":
            s = np.clip((d - o["rad"]) / (o["w"] / 2), -1, 1)
            shade = 0.25 + 0.75 * np.sqrt(np.clip(1 - s * s, 0, 1))
            spec = o["spec"] * np.exp(-((s - o["s0"]) / 0.15) ** 2)
            Lo = level * o["light"] * (o["albedo"] * shade + 0.1 * spec)
        else:
            gx = (xx / cam.W - 0.5) * o["grad"][0] + (yy / cam.H - 0.5) * o["grad"][1]
            edge = np.exp(-np.maximum(-(d - o["rad"]), 0) / 3.0)
            Lo = level * o["light"] * (o["albedo"] * (1 + gx) + 0.15 * o["edge_bright"] * edge)
        self.occ_alpha = alpha
        self.occ_L = np.maximum(Lo, 0)

    # ---------------------------------------------------------------- camera chain
    def draw_camera_params(self):
        r = self.rng
        cam = self.cam
        p = {}
        p["gamma"] = 1.0 if r.uniform() < 0.3 else r.uniform(0.45, 0.7)
        p["target"] = r.uniform(0.25, 0.6)
        p["metering"] = str(r.choice(["median", "part"], p=[0.6, 0.4]))
        p["vig"] = r.uniform(0.1, 0.6)
        p["b0"] = r.uniform(0.5, 1.5)
        p["sig0"] = r.uniform(0.3, 0.55)
        sgn = 1 if r.uniform() < 0.5 else -1
        zf = self.z0 * (1 + sgn * r.uniform(0.03, 0.3))
        p["A_b"] = p["b0"] / abs(1 / zf - 1 / self.z0)
        p["zf"] = zf
        p["glare"] = r.uniform(0.005, 0.04)
        p["glare_sig"] = r.uniform(15.0, 60.0)
        p["motion"] = (r.uniform(0.5, 3.0), r.uniform(0, math.pi)) if r.uniform() < 0.25 else None
        p["FW"] = math.exp(r.uniform(math.log(3000.0), math.log(25000.0)))
        p["read"] = r.uniform(10.0, 60.0)
        p["bloom"] = r.uniform(2.0, 10.0) if r.uniform() < 0.3 else None
        p["smear"] = r.uniform(2e-4, 2e-3) if r.uniform() < 0.3 else None
        p["knee"] = (r.uniform(0.8, 0.95), r.uniform(0.3, 0.6)) if r.uniform() < 0.4 else None
        p["aperture"] = r.uniform(0.0, 0.7) if r.uniform() < 0.7 else 0.0
        p["analog"] = r.uniform(0.4, 2.5)
        p["hlp"] = r.uniform(0.3, 0.8)
        p["jitter"] = r.uniform(0.0, 0.12) if r.uniform() < 0.5 else 0.0
        p["interlace"] = r.uniform(0.1, 0.6) * (1 if r.uniform() < 0.5 else -1) if r.uniform() < 0.2 else 0.0
        p["offset"] = r.uniform(3.0, 20.0)
        p["gain"] = r.uniform(0.85, 1.08)
        H, W = cam.H, cam.W
        p["n1"] = r.standard_normal((H, W)).astype(F32)
        p["n2"] = r.standard_normal((H, W)).astype(F32)
        p["n3"] = r.standard_normal((H, W)).astype(F32)
        p["row_jit"] = r.standard_normal(H)
        hits = np.zeros((H, W), F32)
        if r.uniform() < 0.5:
            for _ in range(int(r.poisson(r.uniform(2, 40)))):
                y, x = int(r.integers(H)), int(r.integers(W))
                amp = r.uniform(30.0, 200.0) / 255.0
                u = r.uniform()
                if u < 0.6:
                    pts = [(0, 0)]
                elif u < 0.85:
                    pts = [(0, 0), (int(r.integers(-1, 2)), int(r.integers(-1, 2)))]
                else:
                    a = r.uniform(0, 2 * math.pi)
                    pts = [(int(round(k * math.sin(a))), int(round(k * math.cos(a)))) for k in range(int(r.integers(3, 7)))]
                for k, (dy, dx) in enumerate(pts):
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < H and 0 <= xx < W:
                        hits[yy, xx] += amp * (0.7 ** k)
        p["hits"] = hits
        hot = np.zeros((H, W), F32)
        if r.uniform() < 0.6:
            m = int(r.integers(20, 400))
            hot[r.integers(0, H, m), r.integers(0, W, m)] = r.exponential(12.0, m)
        p["hot"] = hot
        self.cp = p

    def fft_setup(self, shape, pad):
        Hp, Wp = shape[0] + 2 * pad, shape[1] + 2 * pad
        fy = np.fft.fftfreq(Hp)[:, None]
        fx = np.fft.rfftfreq(Wp)[None, :]
        return Hp, Wp, fx, fy

    def kfft(self, key, make, Hp, Wp):
        cache = self.__dict__.setdefault("_kcache", {})
        k = (key, Hp, Wp)
        if k not in cache:
            cache[k] = self.kernel_fft(make(), Hp, Wp)
        return cache[k]

    @staticmethod
    def kernel_fft(ker, Hp, Wp):
        K = np.zeros((Hp, Wp))
        kh, kw = ker.shape
        K[:kh, :kw] = ker
        K = np.roll(K, (-(kh // 2), -(kw // 2)), axis=(0, 1))
        return np.fft.rfft2(K)

    @staticmethod
    def disc_kernel(b):
        rr = int(math.ceil(b)) + 1
        ss = 5
        off = (np.arange(ss) + 0.5) / ss - 0.5
        y = np.arange(-rr, rr + 1)[:, None, None, None] + off[None, None, :, None]
        x = np.arange(-rr, rr + 1)[None, :, None, None] + off[None, None, None, :]
        k = ((x * x + y * y) <= b * b).mean(axis=(2, 3))
        return k / k.sum()

    def post(self, L, noisy):
        cam, p = self.cam, self.cp
        H, W = cam.H, cam.W
        yy, xx = np.mgrid[0:H, 0:W].astype(float)
        rn = np.hypot(xx - cam.cx, yy - cam.cy) / math.hypot(W / 2, H / 2)
        vig = 1.0 / (1 + p["vig"] * rn * rn) ** 2
        E = L * vig * self.k_exp
        pad = 24
        Hp, Wp, fx, fy = self.fft_setup((H, W), pad)
        G = np.exp(-2 * math.pi ** 2 * p["sig0"] ** 2 * (fx * fx + fy * fy))
        Ep = np.pad(E, pad, mode="reflect")
        F = np.fft.rfft2(Ep)
        bmap = np.clip(p["A_b"] * np.abs(1 / p["zf"] - 1 / np.maximum(self.zpix, 1.0)), 0, 8.0)
        levels = [0.0, 0.5, 0.9, 1.4, 2.0, 3.0, 4.5, 6.0, 8.0]
        lo_i = np.clip(np.searchsorted(levels, bmap, side="right") - 1, 0, len(levels) - 2)
        out = np.zeros((H, W))
        needed = np.unique(np.concatenate([lo_i, lo_i + 1]))
        blurred = {}
        for li in needed:
            b = levels[li]
            Kf = G if b < 0.3 else G * self.kfft(("disc", b), lambda: self.disc_kernel(b), Hp, Wp)
            blurred[li] = np.fft.irfft2(F * Kf, s=(Hp, Wp))[pad:pad + H, pad:pad + W]
        lv = np.array(levels)
        fr = np.clip((bmap - lv[lo_i]) / (lv[lo_i + 1] - lv[lo_i]), 0, 1)
        for li in needed:
            out += np.where(lo_i == li, 1 - fr, 0) * blurred[li] + np.where(lo_i + 1 == li, fr, 0) * blurred[li]
        E = out
        if self.occ is not None:
            o = self.occ
            bo = float(np.clip(p["A_b"] * abs(1 / p["zf"] - 1 / o["z"]), 2.0, 14.0))
            padb = 32
            Hq, Wq, fxq, fyq = self.fft_setup((H, W), padb)
            if getattr(self, "_occ_blur", None) is None:
                Kf = self.kfft(("disc", bo), lambda: self.disc_kernel(bo), Hq, Wq)
                a = np.fft.irfft2(np.fft.rfft2(np.pad(self.occ_alpha, padb, mode="edge")) * Kf,
                                  s=(Hq, Wq))[padb:padb + H, padb:padb + W]
                aL = np.fft.irfft2(np.fft.rfft2(np.pad(self.occ_alpha * self.occ_L * vig * self.k_exp, padb,
                                                       mode="edge")) * Kf, s=(Hq, Wq))[padb:padb + H, padb:padb + W]
                a = np.clip(a, 0, 1)
                self._occ_blur = (a, aL)
            a, aL = self._occ_blur
            self.occ_alpha_blur = a
            E = aL + (1 - a) * E
        # veiling glare
        pg = int(min(3 * p["glare_sig"], 160))
        Hg, Wg, fxg, fyg = self.fft_setup((H, W), pg)
        Gg = np.exp(-2 * math.pi ** 2 * p["glare_sig"] ** 2 * (fxg * fxg + fyg * fyg))
        E = E + p["glare"] * np.fft.irfft2(np.fft.rfft2(np.pad(E, pg, mode="reflect")) * Gg,
                                           s=(Hg, Wg))[pg:pg + H, pg:pg + W]
        if p["motion"] is not None:
            ln, ang = p["motion"]
            n = int(math.ceil(ln)) + 2
            k = np.zeros((2 * n + 1, 2 * n + 1))
            for s_ in np.linspace(-ln / 2, ln / 2, 41):
                x, y = n + s_ * math.cos(ang), n + s_ * math.sin(ang)
                x0, y0 = int(math.floor(x)), int(math.floor(y))
                fx_, fy_ = x - x0, y - y0
                k[y0, x0] += (1 - fx_) * (1 - fy_)
                k[y0, x0 + 1] += fx_ * (1 - fy_)
                k[y0 + 1, x0] += (1 - fx_) * fy_
                k[y0 + 1, x0 + 1] += fx_ * fy_
            k /= k.sum()
            E = np.fft.irfft2(np.fft.rfft2(np.pad(E, pad, mode="reflect")) * self.kfft(("motion",), lambda: k, Hp, Wp),
                              s=(Hp, Wp))[pad:pad + H, pad:pad + W]
        E = np.maximum(E, 0)
        # sensor (electrons)
        FW = p["FW"]
        e = E * FW
        if p["bloom"] is not None:
            ex = np.maximum(e - FW, 0)
            lb = p["bloom"]
            ky = np.exp(-np.abs(np.arange(-30, 31)) / lb)[:, None]
            ky /= ky.sum()
            spill = np.fft.irfft2(np.fft.rfft2(np.pad(ex, pad, mode="constant")) *
                                  self.kfft(("bloom",), lambda: ky, Hp, Wp), s=(Hp, Wp))[pad:pad + H, pad:pad + W]
            e = np.minimum(e, FW) + 0.6 * np.maximum(spill, 0)
        if p["smear"] is not None:
            e = e + p["smear"] * e.sum(axis=0, keepdims=True) / H * 10
        if noisy:
            e = e + np.sqrt(np.maximum(e, 0)) * p["n1"] + p["read"] * p["n2"]
        S = np.clip(e / FW, 0, 1)
        V = S ** p["gamma"]
        if p["knee"] is not None:
            k0, sl = p["knee"]
            V = np.where(V > k0, k0 + (V - k0) * sl, V) / (k0 + (1 - k0) * sl)
        if p["aperture"] > 0:
            Ga = np.exp(-2 * math.pi ** 2 * 0.9 ** 2 * (fx * fx + fy * fy))
            Vb = np.fft.irfft2(np.fft.rfft2(np.pad(V, pad, mode="reflect")) * Ga, s=(Hp, Wp))[pad:pad + H, pad:pad + W]
            V = V + p["aperture"] * (V - Vb)
        if noisy:
            V = V + p["hits"] + p["analog"] / 255.0 * p["n3"]
        # analog bandwidth: horizontal low-pass
        Gh = np.exp(-2 * math.pi ** 2 * p["hlp"] ** 2 * (fx * fx))
        V = np.fft.irfft2(np.fft.rfft2(np.pad(V, pad, mode="reflect")) * Gh, s=(Hp, Wp))[pad:pad + H, pad:pad + W]
        # line jitter and field offset (symmetric, so no net shift)
        if p["jitter"] > 0 or p["interlace"] != 0:
            sh = p["jitter"] * p["row_jit"] + np.where(np.arange(H) % 2 == 0, 0.5, -0.5) * p["interlace"]
            xs = np.arange(W, dtype=float)
            V = np.stack([np.interp(xs - sh[i], xs, V[i]) for i in range(H)])
        DN = p["offset"] + p["gain"] * 255.0 * V
        if noisy:
            DN = DN + p["hot"]
        return DN

    def exposure(self):
        cam, p = self.cam, self.cp
        H, W = cam.H, cam.W
        yy, xx = np.mgrid[0:H, 0:W].astype(float)
        rn = np.hypot(xx - cam.cx, yy - cam.cy) / math.hypot(W / 2, H / 2)
        vig = 1.0 / (1 + p["vig"] * rn * rn) ** 2
        wgt = np.exp(-((xx - cam.cx) ** 2 + (yy - cam.cy) ** 2) / (2 * (0.3 * W) ** 2))
        E = self.L0 * vig
        tgt = p["target"] ** (1.0 / p["gamma"])
        on_part = self.part_frac > 0.5
        mode = p["metering"]
        if on_part.sum() < 200:
            mode = "centre"
        if mode == "median":
            # operator sets the exposure on the part itself (glints are left to clip)
            self.k_exp = tgt / max(float(np.median(E[on_part])), 1e-12)
            return
        if mode == "part":
            wgt = wgt * on_part
        k = tgt / max(float((E * wgt).sum() / wgt.sum()), 1e-12)
        for _ in range(6):
            m = float((np.minimum(E * k, 1.0) * wgt).sum() / wgt.sum())
            k *= float(np.clip(tgt / max(m, 1e-9), 0.5, 4.0))
        self.k_exp = k

    # ---------------------------------------------------------------- labels
    def mark_geometry(self):
        """Projection, facing, in-frame of every config marker."""
        cam = self.cam
        out = []
        for mk in self.marks:
            Pc = self.obj_to_cam(mk.p[None, :])[0]
            g = dict(id=mk.id, mk=mk, z=float(Pc[2]))
            u, v, ok = cam.project(Pc[None, :])
            g["x"], g["y"] = float(u[0]), float(v[0])
            g["front"] = Pc[2] > 1.0
            g["ok"] = bool(ok[0])
            ncam = self.R @ mk.n
            g["facing"] = float(-Pc @ ncam) > 0
            g["in_frame"] = g["front"] and g["ok"] and g["facing"] and \
                (-0.5 <= g["x"] <= cam.W - 0.5) and (-0.5 <= g["y"] <= cam.H - 0.5)
            g["r_px"] = cam.fx * mk.R / max(Pc[2], 1.0)
            out.append(g)
        return out

    def scene_occluded(self, targets):
        """targets: (n,3) object points; True where something lies in front of them."""
        D = targets - self.C[None, :]
        dist = np.linalg.norm(D, axis=1)
        D = D / dist[:, None]
        t, sid, part, aux = self.trace(self.C, D)
        return t < dist - 0.01

    def visibility(self, geo):
        cam = self.cam
        alpha_b = getattr(self, "occ_alpha_blur", None)
        nd = 300
        k = np.arange(nd)
        rho = np.sqrt((k + 0.5) / nd)
        th = k * math.pi * (3 - math.sqrt(5))
        for g in geo:
            g["visible"] = False
            g["difficult"] = False
            g["seen"] = 0.0
            if not g["in_frame"]:
                continue
            mk = g["mk"]
            face = mk.face
            R = mk.R
            pts = mk.p[None, :] + (R * rho * np.cos(th))[:, None] * face.u[None, :] + \
                (R * rho * np.sin(th))[:, None] * face.v[None, :]
            u, v, ok = cam.project(self.obj_to_cam(pts))
            inf = ok & (u >= -0.5) & (u <= cam.W - 0.5) & (v >= -0.5) & (v <= cam.H - 0.5)
            occ = self.scene_occluded(pts)
            seen = inf & ~occ
            wgt = seen.astype(float)
            if alpha_b is not None:
                uu = np.clip(np.round(u).astype(int), 0, cam.W - 1)
                vv = np.clip(np.round(v).astype(int), 0, cam.H - 1)
                wgt = wgt * (1 - alpha_b[vv, uu])
            frac = float(wgt.mean())
            g["seen"] = frac
            # points within 1.5 px of the centre, in the image
            ang = np.linspace(0, 2 * math.pi, 16, endpoint=False)
            ring = [(0.0, 0.0)] + [(1.5 * math.cos(a), 1.5 * math.sin(a)) for a in ang] + \
                [(0.75 * math.cos(a), 0.75 * math.sin(a)) for a in ang[::2]]
            iu = np.array([g["x"] + a for a, b in ring])
            iv = np.array([g["y"] + b for a, b in ring])
            dcam = cam.rays(iu, iv)
            Dd = self.cam_to_obj_dir(dcam)
            tt = ((mk.p - self.C) @ mk.n) / (Dd @ mk.n)
            Q = self.C[None, :] + tt[:, None] * Dd
            near_edge = bool(self.scene_occluded(Q).any())
            if self.occ is not None:
                sdc = float(self.occ_sd(np.array([g["x"]]), np.array([g["y"]]))[0])
                if sdc < 1.5:
                    near_edge = True
            border = min(g["x"] + 0.5, cam.W - 0.5 - g["x"], g["y"] + 0.5, cam.H - 0.5 - g["y"])
            if border < 1.5:
                near_edge = True
            g["visible"] = frac >= 0.3
            g["difficult"] = bool(g["visible"] and (frac < 0.6 or near_edge))

    def measure_contrast(self, img_nf, img_noisy, geo):
        """Noise-free contrast (DN) and local noise of each visible, non-difficult mark."""
        cam = self.cam
        _, d_pix = camera_rays(cam, self.S)
        res = {}
        for k, g in enumerate(geo):
            if not g["visible"] or g["difficult"]:
                continue
            mk = g["mk"]
            rp = g["r_px"] * 2.8 + 3
            x0, x1 = int(max(0, g["x"] - rp)), int(min(cam.W, g["x"] + rp + 1))
            y0, y1 = int(max(0, g["y"] - rp)), int(min(cam.H, g["y"] + rp + 1))
            D = self.cam_to_obj_dir(d_pix[y0:y1, x0:x1].reshape(-1, 3))
            tt = ((mk.p - self.C) @ mk.n) / (D @ mk.n)
            Q = self.C[None, :] + tt[:, None] * D
            rho = np.linalg.norm(Q - mk.p[None, :], axis=1).reshape(y1 - y0, x1 - x0) / mk.R
            ff = self.face_frac[self.solids.index(mk.solid)][y0:y1, x0:x1]
            ok = ff > 0.99
            if self.occ is not None:
                ok &= self.occ_alpha_blur[y0:y1, x0:x1] < 0.1
            core = rho < 0.55
            if not core.any():
                core = rho == rho.min()
            if mk.prm.get("ring") is True:      # retro dot printed on a black ring: ring vs dot
                ring_in, ring_out = 1.2, mk.prm["ring_out"] - 0.05
            else:
                ring_in, ring_out = 1.6, 2.6
            ann = (rho > ring_in) & (rho < ring_out) & ok
            # keep other marks out of the annulus
            for other in self.marks:
                if other is mk:
                    continue
                dd = np.linalg.norm(Q - other.p[None, :], axis=1).reshape(rho.shape) / other.R
                ann &= dd > 2.0
            if ann.sum() < 6:
                continue
            a_nf = img_nf[y0:y1, x0:x1]
            c_val = float(a_nf[core].mean())
            a_val = float(np.median(a_nf[ann]))
            C = a_val - c_val if self.appearance == "dark" else c_val - a_val
            dn = (img_noisy - img_nf)[y0:y1, x0:x1][ann]
            sig = float(1.4826 * np.median(np.abs(dn - np.median(dn))))
            res[k] = (C, sig)
        return res

    # ---------------------------------------------------------------- main
    def render(self):
        self.setup_pose()
        self.build_scene()
        geo = self.mark_geometry()
        self.build_occluder(geo)
        self.draw_camera_params()
        self.obs0 = math.radians(self.marks[0].prm.get("obs0", 3.0))
        l0 = self.lights[0]["cam"]
        self.obs_typ = math.atan2(float(np.linalg.norm(l0[:2])), self.z0)
        self.shade_primary()
        self.mark_deltas()
        self.pixel_maps()
        if self.occ is not None:
            self.occluder_maps()
        self.exposure()
        scales = np.ones(len(self.marks))
        img_nf = self.post(self.compose(scales), noisy=False)
        self.visibility(geo)
        img_n = self.post(self.compose(scales), noisy=True)
        stats = self.measure_contrast(img_nf, img_n, geo)
        for it in range(4):
            low = {}
            for k, (C, sig) in stats.items():
                cmin = max(MIN_CONTRAST_DN, MIN_CONTRAST_SIGMA * sig)
                if C < cmin:
                    low[k] = (C, cmin)
            if not low:
                break
            for k, (C, cmin) in low.items():
                scales[k] *= float(np.clip(1.2 * cmin / max(C, 0.5), 1.15, 4.0))
            img_nf = self.post(self.compose(scales), noisy=False)
            st2 = self.measure_contrast(img_nf, img_n, geo)
            stats = {k: (st2[k][0], stats[k][1]) for k in st2 if k in stats}
        # a mark the camera cannot show (e.g. washed out inside a saturated glint)
        # is not labelled as a clear mark
        washed = 0
        for k, (C, sig) in stats.items():
            cmin = max(MIN_CONTRAST_DN, MIN_CONTRAST_SIGMA * sig)
            if C < 0.5 * cmin:
                geo[k]["visible"] = False
                geo[k]["difficult"] = False
                washed += 1
            elif C < cmin:
                geo[k]["difficult"] = True
        img = self.post(self.compose(scales), noisy=True)
        img = np.clip(np.round(img), 0, 255).astype(np.uint8)
        markers = []
        for g in sorted(geo, key=lambda g: g["id"]):
            e = dict(id=g["id"])
            if g["front"]:
                e["x"] = round(g["x"], 4)
                e["y"] = round(g["y"], 4)
            else:
                e["x"] = None
                e["y"] = None
            e["visible"] = bool(g["visible"])
            e["difficult"] = bool(g["difficult"])
            markers.append(e)
        info = dict(contrast={g["id"]: stats[k][0] for k, g in enumerate(geo) if k in stats},
                    boosted=int((scales > 1).sum()), washed=washed, occluded=self.occ is not None, kind=self.kind)
        return img, markers, info


# =============================================================== driver
def render_one(args):
    cfg, seed, index, S, occlusion, scene, outdir = args
    cam = Camera(cfg["camera"])
    r = ImageRenderer(cfg, cam, S, seed, index, occlusion, scene)
    img, markers, info = r.render()
    name = "images/%06d.png" % (index + 1)
    Image.fromarray(img, mode="L").save(os.path.join(outdir, name), optimize=False)
    pose = dict(rvec=[float(x) for x in r.rvec], tvec=[float(x) for x in r.tvec])
    return dict(file=name, pose=pose, markers=markers), info


def check_config(cfg, path):
    def fail(field, what):
        sys.exit("%s: field %s: %s" % (path, field, what))
    if cfg.get("format") != "itertag-constellation/1":
        fail("format", "expected \"itertag-constellation/1\"")
    app = cfg.get("marker", {}).get("appearance")
    if app not in ("bright", "dark"):
        fail("marker.appearance", "expected \"bright\" or \"dark\"")
    if not float(cfg["marker"].get("diameter_mm", 0)) > 0:
        fail("marker.diameter_mm", "expected a positive number")
    if len(cfg.get("markers", [])) < 4:
        fail("markers", "expected at least 4 markers")
    for k in ("width", "height", "fx", "fy", "cx", "cy"):
        if k not in cfg.get("camera", {}):
            fail("camera." + k, "missing")
    for k in ("distance_mm", "max_tilt_deg", "roll_deg", "max_off_axis_deg"):
        if k not in cfg.get("working_range", {}):
            fail("working_range." + k, "missing")


def main(argv=None):
    ap = argparse.ArgumentParser(
        description="Independent physically-based renderer: writes an itertag-dataset/1 folder "
                    "(labels.json, constellation.json, images/NNNNNN.png) for a constellation config.",
        epilog="Example: /usr/bin/python3 scripts/independent_render.py --config configs/pipe_flange.json "
               "--out /tmp/ir/pf --images 200 --seed 1")
    ap.add_argument("--config", required=True, help="constellation config (itertag-constellation/1 JSON)")
    ap.add_argument("--out", required=True, help="output dataset folder (created if missing)")
    ap.add_argument("--images", type=int, required=True, help="number of images to render")
    ap.add_argument("--seed", type=int, required=True, help="random seed; same seed => byte-identical output")
    ap.add_argument("--train-fraction", type=float, default=0.5,
                    help="fraction of images put in the \"train\" split (the rest are \"test\"); default 0.5")
    ap.add_argument("--occlusion", type=float, default=0.15,
                    help="fraction of images with a foreground occluder (cable or tool edge) aimed at a mark; "
                         "default 0.15")
    ap.add_argument("--supersample", type=int, default=3,
                    help="sub-pixels per pixel side traced through the camera model; default 3 (3x3)")
    ap.add_argument("--scene", choices=["auto", "flange", "plate"], default="auto",
                    help="body built around the marks: flange (marks ring a bore on one plane), plate "
                         "(a face per mark plane on a base plate) or auto (flange when the layout is a ring); "
                         "default auto")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1),
                    help="worker processes (output does not depend on it); default min(2, CPUs)")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    a = ap.parse_args(argv)
    if a.images < 1:
        ap.error("--images must be at least 1")
    if not 0.0 <= a.train_fraction <= 1.0:
        ap.error("--train-fraction must be in [0, 1]")
    if not 0.0 <= a.occlusion <= 1.0:
        ap.error("--occlusion must be in [0, 1]")
    if a.supersample < 1 or a.supersample > 8:
        ap.error("--supersample must be in 1..8")
    with open(a.config, "rb") as f:
        raw = f.read()
    cfg = json.loads(raw.decode("utf-8"))
    check_config(cfg, a.config)
    os.makedirs(os.path.join(a.out, "images"), exist_ok=True)
    shutil.copyfile(a.config, os.path.join(a.out, "constellation.json"))
    n_train = int(round(a.images * a.train_fraction))
    perm = np.random.default_rng([a.seed & 0xFFFFFFFF, 0x5B17]).permutation(a.images)
    train = set(int(i) for i in perm[:n_train])
    jobs = [(cfg, a.seed, i, a.supersample, a.occlusion, a.scene, a.out) for i in range(a.images)]
    t0 = time.time()
    entries = [None] * a.images
    infos = [None] * a.images
    if a.jobs > 1 and a.images > 1:
        import multiprocessing as mp
        with mp.get_context("fork").Pool(a.jobs) as pool:
            for i, (e, info) in enumerate(pool.imap(render_one, jobs, chunksize=1)):
                entries[i], infos[i] = e, info
                if not a.quiet and ((i + 1) % 10 == 0 or i + 1 == a.images):
                    print("%d/%d images, %.1f s" % (i + 1, a.images, time.time() - t0), file=sys.stderr)
    else:
        for i, jb in enumerate(jobs):
            entries[i], infos[i] = render_one(jb)
            if not a.quiet and ((i + 1) % 10 == 0 or i + 1 == a.images):
                print("%d/%d images, %.1f s" % (i + 1, a.images, time.time() - t0), file=sys.stderr)
    images = []
    for i, e in enumerate(entries):
        images.append(dict(file=e["file"], split="train" if i in train else "test", pose=e["pose"],
                           markers=e["markers"]))
    labels = {"format": "itertag-dataset/1", "constellation": "constellation.json", "images": images}
    tmp = os.path.join(a.out, "labels.json.tmp")
    with open(tmp, "w") as f:
        json.dump(labels, f, indent=1)
        f.write("\n")
    os.replace(tmp, os.path.join(a.out, "labels.json"))
    if not a.quiet:
        vis = sum(m["visible"] for e in images for m in e["markers"])
        dif = sum(m["visible"] and m["difficult"] for e in images for m in e["markers"])
        occ = sum(1 for i in infos if i["occluded"])
        boosted = sum(i["boosted"] for i in infos)
        washed = sum(i["washed"] for i in infos)
        cs = [c for i in infos for c in i["contrast"].values()]
        print("wrote %d images to %s in %.1f s: %d visible marks (%d difficult), %d occluded images, "
              "%d marks strengthened to stay visible, %d washed out (labelled not visible); contrast of clear marks (DN) median %.1f, 10%% %.1f"
              % (a.images, a.out, time.time() - t0, vis, dif, occ, boosted, washed,
                 float(np.median(cs)) if cs else float("nan"),
                 float(np.percentile(cs, 10)) if cs else float("nan")), file=sys.stderr)


if __name__ == "__main__":
    main()
