"""Remesh cost against air-mesh size, recoloring full vs incremental, and the flip-parameter sweep.

    python benchmarks/bench_remesh.py [--device cpu] [--quick]

Part 1: a jittered grid triangulation (random diagonals) of ~1k / 10k / 100k triangles is sheared by
1.5 so that most edges want to flip (global), or a small disc in it (radius 0.1 of the side) is
turned by 0.6 rad (local, a few % of the triangles change); one remesh call is timed (fresh Remesher per repetition, starting from the mesh remeshed to convergence on the
undistorted points), then
the air triangles are recolored in full (``color_constraints``, balanced to 1.1 and unbalanced) and
incrementally (``recolor_changed`` on the changed triangles). Also timed: a remesh call that finds
nothing to flip (the steady state), Remesher construction, and the min-quality reduction (atomic-min
kernel vs numpy min on the host copy).

Part 2 (parameter sweep), remeshing every step, for each (flip_quality, flip_hysteresis): flips,
back-flips (an edge flipped back to the pair it had before its previous flip), the worst and mean min
quality seen before each step's remesh (what the solver faces), and the most triangles inverted at
once (no solver here pushes them back; the remesher never flips an inverted triangle). Scenarios:
- annulus_fast / annulus_jitter: the air mesh of a one-spacing gap between a disc (200 boundary
  particles) and a fixed frame (207): 407 air triangles whose vertices are all object particles,
  the ring edges constrained; the disc slides 0.3 (0.02) spacing per step with +-0.03 (0.05)
  spacing of fresh noise on every particle per step.
- grid_twist: a jittered grid (1.8k triangles) whose inner disc turns once: the area-preserving twist
  compresses the point cloud about 6:1, so every triangulation gets thin (worst case).

Writes benchmarks/results/remesh.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import numpy as np
import warp as wp

from airmesh_warp.coloring import color_balance, color_constraints, recolor_changed, validate_coloring
from airmesh_warp.kernels import remesh as kr
from airmesh_warp.remesh import Remesher, _quality64, validate_triangulation


@wp.kernel
def min_reduce(values: wp.array(dtype=float), result: wp.array(dtype=float)):
    """result[0] = min(result[0], values[i]) (the atomic reduction measured against numpy's min)."""
    i = wp.tid()
    wp.atomic_min(result, 0, values[i])


def grid_mesh(n, rng, jitter=0.2):
    idx = np.arange((n + 1) * (n + 1)).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    diag = rng.random(a.size) < 0.5
    t1 = np.where(diag[:, None], np.stack([a, b, d], 1), np.stack([a, b, c], 1))
    t2 = np.where(diag[:, None], np.stack([b, c, d], 1), np.stack([a, c, d], 1))
    x, y = np.meshgrid(np.arange(n + 1, dtype=np.float64), np.arange(n + 1, dtype=np.float64))
    p = np.stack([x.ravel(), y.ravel()], 1) + rng.uniform(-jitter, jitter, ((n + 1) ** 2, 2))
    return np.concatenate([t1, t2]).astype(np.int32), p


def shear(p, s):
    q = p.copy()
    q[:, 0] += s * p[:, 1]
    return q


def twist(p, center, r1, r2, theta):
    """Points within r1 of center rotate rigidly by theta, beyond r2 stay, linear blend between: the
    air between a spinning disc and a fixed frame."""
    c = p - center
    r = np.hypot(c[:, 0], c[:, 1])
    ang = theta * np.clip((r2 - r) / (r2 - r1), 0.0, 1.0)
    cs, sn = np.cos(ang), np.sin(ang)
    return np.stack([c[:, 0] * cs - c[:, 1] * sn, c[:, 0] * sn + c[:, 1] * cs], 1) + center


def to_device(p2, device):
    p3 = np.zeros((p2.shape[0], 3), np.float32)
    p3[:, :2] = p2
    return wp.array(p3, dtype=wp.vec3, device=device)


def timed(fn, reps):
    out, ts = None, []
    for _ in range(reps):
        t = time.perf_counter()
        out = fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return out, statistics.median(ts)


def bench_sizes(device, sizes, reps, distortion="shear"):
    rows = []
    for n in sizes:
        rng = np.random.default_rng(n)
        tris, p0 = grid_mesh(n, rng)
        num_particles = p0.shape[0]
        # Start from the converged mesh of the undistorted points, so only the distortion causes flips.
        r0 = Remesher(tris, None, device=device)
        r0.remesh(to_device(p0.astype(np.float32).astype(np.float64), device))
        tris = r0.triangles.copy()
        if distortion == "shear":  # global: most edges flip
            p = shear(p0, 1.5)
        else:  # local: a disc of radius 0.1 n turned by 0.6 rad, blended out to 0.2 n
            p = twist(p0, n / 2.0, 0.1 * n, 0.2 * n, 0.6)
        p = p.astype(np.float32).astype(np.float64)
        assert validate_triangulation(p, tris) == [], "the distortion itself inverted triangles"
        pos = to_device(p, device)
        r, t_init = timed(lambda: Remesher(tris, None, device=device), reps)
        r.remesh(pos)  # warm-up (kernel load)
        results = []
        ms = []
        for _ in range(reps):
            r = Remesher(tris, None, device=device)
            wp.synchronize_device(device)
            res = r.remesh(pos)
            results.append(res)
            ms.append(res.milliseconds)
        res = results[-1]
        assert validate_triangulation(p, r.triangles) == []
        _, t_steady = timed(lambda: r.remesh(pos), reps)
        q0 = _quality64(p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]).min()

        # Colors before the flips (what the solver holds), then recolor after them.
        colors0, nc0 = color_constraints(tris, num_particles)
        (full, nfull), t_full = timed(lambda: color_constraints(r.triangles, num_particles), reps)
        (fullu, nfullu), t_full_unbal = timed(
            lambda: color_constraints(r.triangles, num_particles, balance_ratio=None), reps
        )
        (inc, ninc), t_inc = timed(
            lambda: recolor_changed(r.triangles, colors0, res.changed_triangles, num_particles), reps
        )
        assert validate_coloring(r.triangles, full) and validate_coloring(r.triangles, inc)

        # min reduction: atomic kernel vs numpy on the host copy (quality kernel included in both)
        qd = wp.zeros(len(tris), dtype=float, device=device)
        mn = wp.zeros(1, dtype=float, device=device)

        def min_atomic():
            wp.launch(kr.compute_triangle_quality, dim=len(tris), inputs=[pos, r.triangles_device], outputs=[qd], device=device)
            mn.fill_(1e30)
            wp.launch(min_reduce, dim=len(tris), inputs=[qd], outputs=[mn], device=device)
            return float(mn.numpy()[0])

        def min_numpy():
            wp.launch(kr.compute_triangle_quality, dim=len(tris), inputs=[pos, r.triangles_device], outputs=[qd], device=device)
            return float(qd.numpy().min())

        min_atomic()
        (m1, t_atomic), (m2, t_np) = timed(min_atomic, reps), timed(min_numpy, reps)
        assert abs(m1 - m2) < 1e-6

        row = dict(
            distortion=distortion,
            triangles=len(tris),
            particles=num_particles,
            flips=res.flips,
            changed_triangles=int(res.changed_triangles.size),
            rounds=res.rounds,
            min_quality_before=float(q0),
            min_quality_after=res.min_quality,
            remesh_ms=statistics.median(ms),
            remesh_steady_ms=t_steady,
            init_ms=t_init,
            full_color_ms=t_full,
            full_color_unbalanced_ms=t_full_unbal,
            incremental_color_ms=t_inc,
            colors_full=nfull,
            colors_full_unbalanced=nfullu,
            colors_incremental=ninc,
            balance_full=color_balance(full, nfull),
            balance_incremental=color_balance(inc, ninc),
            min_atomic_ms=t_atomic,
            min_numpy_ms=t_np,
        )
        rows.append(row)
        print(
            f"{row['triangles']:>7} tris | flips {row['flips']:>6} rounds {row['rounds']:>2} q {q0:.3f}->{res.min_quality:.3f} | "
            f"remesh {row['remesh_ms']:8.2f} ms  steady {t_steady:6.2f} ms  init {t_init:7.2f} ms | "
            f"color full {t_full:8.2f} ms ({nfull} c, bal {row['balance_full']:.2f})  unbal {t_full_unbal:7.2f} ms  "
            f"incr {t_inc:6.2f} ms ({ninc} c, bal {row['balance_incremental']:.2f}) | "
            f"min atomic {t_atomic:.3f} ms numpy {t_np:.3f} ms",
            flush=True,
        )
    return rows


def annulus_mesh(m_in, m_out, r_in, r_out):
    """Air mesh of the gap between a disc (m_in boundary particles on radius r_in) and a frame (m_out on
    r_out): one strip of CCW triangles whose vertices are all object particles, as in an air mesh."""
    ai = 2 * np.pi * np.arange(m_in) / m_in
    ao = 2 * np.pi * (np.arange(m_out) + 0.5) / m_out
    p = np.concatenate([r_in * np.stack([np.cos(ai), np.sin(ai)], 1), r_out * np.stack([np.cos(ao), np.sin(ao)], 1)])
    tris, i, j = [], 0, 0
    while i < m_in or j < m_out:
        # advance on the ring whose next particle comes first in angle
        ni = ai[i + 1] if i + 1 < m_in else 2 * np.pi + ai[0]
        nj = ao[j + 1] if j + 1 < m_out else 2 * np.pi + ao[0]
        if j >= m_out or (i < m_in and ni <= nj):
            tris.append([i, m_in + j % m_out, (i + 1) % m_in])
            i += 1
        else:
            tris.append([i % m_in, m_in + j, m_in + (j + 1) % m_out])
            j += 1
    ring_in = np.stack([np.arange(m_in), (np.arange(m_in) + 1) % m_in], 1)
    ring_out = m_in + np.stack([np.arange(m_out), (np.arange(m_out) + 1) % m_out], 1)
    return np.array(tris, np.int32), p, np.concatenate([ring_in, ring_out])


def annulus_scenario(steps, slide, noise):
    """The disc turns by ``slide`` particle spacings per step against the fixed frame; every particle
    gets fresh uniform noise of +-``noise`` spacings per step (solver jitter)."""
    m_in, m_out, r_in = 200, 207, 200 / (2 * np.pi)
    tris, p0, rings = annulus_mesh(m_in, m_out, r_in, r_in + 1.0)  # gap of about one spacing
    assert validate_triangulation(p0, tris, rings) == []
    rng = np.random.default_rng(7)
    noises = [rng.uniform(-noise, noise, p0.shape) for _ in range(steps)]

    def positions(s):
        ang = slide * (s + 1) / r_in
        c, sn = np.cos(ang), np.sin(ang)
        p = p0.copy()
        p[:m_in] = p0[:m_in] @ np.array([[c, sn], [-sn, c]])
        return p + noises[s]

    return tris, rings, positions


def twist_scenario(steps, noise, n=30):
    """Jittered grid whose inner disc (radius 0.25 n) turns once against the fixed frame with a linear
    blend out to radius 0.45 n: area-preserving, so the point cloud itself gets anisotropic (worst case)."""
    rng = np.random.default_rng(7)
    tris, p0 = grid_mesh(n, rng)
    noises = [rng.uniform(-noise, noise, p0.shape) for _ in range(steps)]

    def positions(s):
        return twist(p0, n / 2.0, 0.25 * n, 0.45 * n, 2.0 * np.pi * (s + 1) / steps) + noises[s]

    return tris, None, positions


def sweep(device, scenario, steps, fqs, hys):
    """Remesh every step of ``scenario`` for each (flip_quality, flip_hysteresis)."""
    tris, cons, positions = scenario
    out = []
    for fq in fqs:
        for hy in hys:
            r = Remesher(tris, cons, device=device, flip_quality=fq, flip_hysteresis=hy)
            last = {}  # edge id -> its vertex pair before its latest flip
            flips = backflips = 0
            worst, mins, ms, inverted = np.inf, [], [], 0
            for s in range(steps):
                p = positions(s).astype(np.float32).astype(np.float64)
                q = _quality64(p[r.triangles[:, 0]], p[r.triangles[:, 1]], p[r.triangles[:, 2]])
                inverted = max(inverted, int((q <= 0).sum()))  # before this step's remesh
                ev0 = r.edge_vertices.copy()
                res = r.remesh(to_device(p, device))
                moved = np.flatnonzero(np.any(r.edge_vertices != ev0, axis=1))
                for e in moved.tolist():
                    old = tuple(sorted(ev0[e].tolist()))
                    if last.get(e) == tuple(sorted(r.edge_vertices[e].tolist())):
                        backflips += 1
                    last[e] = old
                flips += res.flips
                worst = min(worst, float(q.min()))
                mins.append(float(q.min()))
                ms.append(res.milliseconds)
            row = dict(
                flip_quality=fq,
                flip_hysteresis=hy,
                flips=flips,
                backflips=backflips,
                worst_min_quality=worst,
                mean_min_quality=float(np.mean(mins)),
                max_inverted=inverted,
                mean_remesh_ms=float(np.mean(ms)),
            )
            out.append(row)
            print(
                f"fq {fq:4.2f} hy {hy:4.2f} | flips {flips:6d} backflips {backflips:5d} | worst min q {worst:7.3f} "
                f"mean min q {row['mean_min_quality']:.3f} | inverted {inverted:3d} | {row['mean_remesh_ms']:.2f} ms/step",
                flush=True,
            )
    return dict(triangles=len(tris), steps=steps, rows=out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--quick", action="store_true", help="small sizes, few repetitions")
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results", "remesh.json"))
    args = ap.parse_args()
    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    sizes = [22, 71] if args.quick else [22, 71, 224]  # 968, 10082, 100352 triangles
    reps = 3 if args.quick else 5
    print(f"device {args.device}: remesh after a 1.5 shear of a jittered grid (global distortion)")
    rows = bench_sizes(args.device, sizes, reps, "shear")
    print(f"device {args.device}: remesh after turning a small disc (radius 0.1 side) by 0.6 rad (local distortion)")
    rows += bench_sizes(args.device, sizes, reps, "twist")
    steps = 100 if args.quick else 300
    fqs = [0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0]
    hys = [0.0, 0.01, 0.02, 0.05, 0.1]
    sweeps = {}
    for name, title, scen in (
        ("annulus_fast", "disc sliding 0.3 spacing/step past a frame, noise 0.03", annulus_scenario(steps, 0.3, 0.03)),
        ("annulus_jitter", "disc sliding 0.02 spacing/step, noise 0.05 (jitter-dominated)", annulus_scenario(steps, 0.02, 0.05)),
        ("grid_twist", "jittered grid, inner disc turned once, noise 0.005 (anisotropic worst case)", twist_scenario(steps, 0.005)),
    ):
        print(f"\nparameter sweep {name}: {title}, {steps} steps; quality before each remesh")
        sweeps[name] = dict(description=title, **sweep(args.device, scen, steps, fqs, hys))
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(
            dict(
                device=args.device,
                machine=platform.processor() or platform.machine(),
                cpu_count=os.cpu_count(),
                warp=wp.config.version,
                sizes=rows,
                sweep=sweeps,
            ),
            f,
            indent=1,
        )
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
