#!/usr/bin/env python3
"""numpy reference of one training step of the communication trainer's speaker network.

The same step as `QNetwork::train_batch` of services/comms-trainer (the hand-written
backend): the situated speaker's CNN (9x9x3 view, two 3x3 convolutions without padding of
8 channels, a dense layer to the `features`-wide representation s, s joined with one extra
input, a dense layer of `hidden` units, a dense layer to 5 Q values; leaky ReLUs of slope
0.1 after every layer but the last), the loss mean(0.5 (Q(s, a) - target)^2), gradients
clipped to a global norm of 10, then one Adam step (beta 0.9 / 0.999, eps 1e-8, the bias
corrections folded into the step size as the Rust code does).

Written independently of the Rust code from that description, vectorized (im2col with
stride tricks, matrix products through OpenBLAS), float32, one thread.

    cargo run --release -p dyad-comms-trainer --example comms_step_bench -- --dump /tmp/step.json
    python3 scripts/bench/comms_step_numpy.py /tmp/step.json [--steps 2000] [--reps 7]

First checks the loss and the parameters after each of the first 3 steps against the Rust
dump (relative max difference), then times `steps` steps on the dump's batch, `reps`
times, and prints one JSON line like the Rust example's: microseconds per step in this
thread's CPU time (time.thread_time) and in wall time.
"""

import os

# One thread, as the Rust step (set before numpy loads OpenBLAS).
for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

F32 = np.float32


def shapes(features, hidden, extra=1, actions=5, c=8):
    """Parameter blocks in the Rust layout: conv weights cout x (ky, kx, ci), dense out x in,
    each followed by its bias."""
    return [
        ("conv1", (c, 9 * 3), c),
        ("conv2", (c, 9 * c), c),
        ("dense_s", (features, 5 * 5 * c), features),
        ("head1", (hidden, features + extra), hidden),
        ("head2", (actions, hidden), actions),
    ]


def unflatten(flat, features, hidden):
    out, off = {}, 0
    for name, wshape, nb in shapes(features, hidden):
        nw = wshape[0] * wshape[1]
        out[name] = (
            flat[off : off + nw].reshape(wshape).copy(),
            flat[off + nw : off + nw + nb].copy(),
        )
        off += nw + nb
    assert off == flat.size, (off, flat.size)
    return out


def flatten(params, features, hidden):
    return np.concatenate(
        [np.concatenate([params[n][0].ravel(), params[n][1]]) for n, _, _ in shapes(features, hidden)]
    )


def im2col(x):
    """(B, H, W, C) -> (B, H-2, W-2, 3*3*C) patches in (ky, kx, ci) order."""
    b, h, w, c = x.shape
    s = x.strides
    v = np.lib.stride_tricks.as_strided(
        x, shape=(b, h - 2, w - 2, 3, 3, c), strides=(s[0], s[1], s[2], s[1], s[2], s[3])
    )
    return v.reshape(b, h - 2, w - 2, 9 * c)


def col2im(dp, h, w, c):
    """Adjoint of im2col: (B, H-2, W-2, 9C) -> (B, H, W, C)."""
    b = dp.shape[0]
    dp = dp.reshape(b, h - 2, w - 2, 3, 3, c)
    dx = np.zeros((b, h, w, c), dtype=dp.dtype)
    for ky in range(3):
        for kx in range(3):
            dx[:, ky : ky + h - 2, kx : kx + w - 2, :] += dp[:, :, :, ky, kx, :]
    return dx


def leaky(z, a):
    return np.where(z > 0, z, a * z)


def dleaky(z, g, a):
    return np.where(z > 0, g, a * g)


class Step:
    def __init__(self, params, features, hidden, leak, grad_clip, eps=1e-8):
        self.p = params
        self.features, self.hidden = features, hidden
        self.leak, self.clip, self.eps = F32(leak), F32(grad_clip), F32(eps)
        self.m = {k: (np.zeros_like(w), np.zeros_like(b)) for k, (w, b) in params.items()}
        self.v = {k: (np.zeros_like(w), np.zeros_like(b)) for k, (w, b) in params.items()}
        self.t = 0

    def __call__(self, obs, extra, actions, targets, lr):
        p, a = self.p, self.leak
        n = obs.shape[0]
        x0 = obs.reshape(n, 9, 9, 3)
        # Forward.
        p1 = im2col(x0)  # (n, 7, 7, 27)
        z1 = p1 @ p["conv1"][0].T + p["conv1"][1]
        h1 = leaky(z1, a)
        p2 = im2col(np.ascontiguousarray(h1))  # (n, 5, 5, 72)
        z2 = p2 @ p["conv2"][0].T + p["conv2"][1]
        h2 = leaky(z2, a).reshape(n, -1)
        z3 = h2 @ p["dense_s"][0].T + p["dense_s"][1]
        s = leaky(z3, a)
        j = np.concatenate([s, extra.reshape(n, -1)], axis=1)
        z4 = j @ p["head1"][0].T + p["head1"][1]
        h4 = leaky(z4, a)
        q = h4 @ p["head2"][0].T + p["head2"][1]
        rows = np.arange(n)
        err = q[rows, actions] - targets
        loss = F32(0.5) * np.sum(err * err) / F32(n)
        # Backward.
        dq = np.zeros_like(q)
        dq[rows, actions] = err / F32(n)
        g = {}
        g["head2"] = (dq.T @ h4, dq.sum(0))
        dz4 = dleaky(z4, dq @ p["head2"][0], a)
        g["head1"] = (dz4.T @ j, dz4.sum(0))
        dz3 = dleaky(z3, (dz4 @ p["head1"][0])[:, : self.features], a)
        g["dense_s"] = (dz3.T @ h2, dz3.sum(0))
        dz2 = dleaky(z2, (dz3 @ p["dense_s"][0]).reshape(z2.shape), a)
        g["conv2"] = (dz2.reshape(-1, 8).T @ p2.reshape(-1, 72), dz2.sum((0, 1, 2)))
        dh1 = col2im(dz2 @ p["conv2"][0], 7, 7, 8)
        dz1 = dleaky(z1, dh1, a)
        g["conv1"] = (dz1.reshape(-1, 8).T @ p1.reshape(-1, 27), dz1.sum((0, 1, 2)))
        # Global-norm clip, then Adam.
        norm = np.sqrt(sum(float(np.sum(gw.astype(np.float64) ** 2) + np.sum(gb.astype(np.float64) ** 2)) for gw, gb in g.values()))
        scale = F32(self.clip / norm) if norm > self.clip else F32(1.0)
        self.t += 1
        b1, b2 = F32(0.9), F32(0.999)
        step = F32(lr) * np.sqrt(F32(1) - b2**self.t) / (F32(1) - b1**self.t)
        for k in p:
            new = []
            for i in range(2):
                gi = g[k][i].astype(F32) * scale
                m = b1 * self.m[k][i] + (F32(1) - b1) * gi
                v = b2 * self.v[k][i] + (F32(1) - b2) * gi * gi
                self.m[k] = (m, self.m[k][1]) if i == 0 else (self.m[k][0], m)
                self.v[k] = (v, self.v[k][1]) if i == 0 else (self.v[k][0], v)
                new.append(p[k][i] - step * m / (np.sqrt(v) + self.eps))
            p[k] = (new[0], new[1])
        return loss


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dump")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--reps", type=int, default=7)
    args = ap.parse_args()
    d = json.load(open(args.dump))
    f, h, n = d["features"], d["hidden"], d["batch"]
    obs = np.asarray(d["obs"], dtype=F32).reshape(n, -1)
    extra = np.asarray(d["extra"], dtype=F32).reshape(n, 1)
    actions = np.asarray(d["actions"], dtype=np.int64)
    targets = np.asarray(d["targets"], dtype=F32)
    before = np.asarray(d["params_before"], dtype=F32)

    def fresh():
        return Step(unflatten(before, f, h), f, h, d["leak"], d["grad_clip"])

    # Check against the Rust step.
    net = fresh()
    worst = 0.0
    for k in range(3):
        loss = net(obs, extra, actions, targets, d["lr"])
        got = flatten(net.p, f, h)
        want = np.asarray(d["params_after"][k], dtype=F32)
        moved = np.max(np.abs(want - before))
        diff = float(np.max(np.abs(got - want)) / moved)
        ldiff = abs(float(loss) - d["losses"][k]) / abs(d["losses"][k])
        worst = max(worst, diff, ldiff)
        print(
            f"step {k + 1}: loss numpy {float(loss):.7f} rust {d['losses'][k]:.7f}; "
            f"max |param diff| / max |param change| = {diff:.2e}",
            file=sys.stderr,
        )
    if worst > 1e-3:
        print(f"MISMATCH with the Rust step: {worst:.2e}", file=sys.stderr)
        sys.exit(1)

    net = fresh()
    for _ in range(min(args.steps, 200)):
        net(obs, extra, actions, targets, d["lr"])
    wall, cpu = [], []
    for _ in range(args.reps):
        c0, t0 = time.thread_time(), time.perf_counter()
        for _ in range(args.steps):
            net(obs, extra, actions, targets, d["lr"])
        wall.append((time.perf_counter() - t0) * 1e6 / args.steps)
        cpu.append((time.thread_time() - c0) * 1e6 / args.steps)
    wall.sort()
    cpu.sort()
    print(
        json.dumps(
            {
                "backend": "numpy",
                "numpy": np.__version__,
                "features": f,
                "hidden": h,
                "batch": n,
                "steps": args.steps,
                "reps": args.reps,
                "median_cpu_us_per_step": cpu[len(cpu) // 2],
                "best_cpu_us_per_step": cpu[0],
                "median_wall_us_per_step": wall[len(wall) // 2],
                "best_wall_us_per_step": wall[0],
                "check_worst_rel_diff": worst,
            }
        )
    )


if __name__ == "__main__":
    main()
