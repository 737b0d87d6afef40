#!/usr/bin/env python3
"""numpy/scipy reference of the task library's ergodic MPC step (the same controller as
services/task-library/src/planner.rs: same models, basis, cost, Gauss-Newton QP solved by
Clarabel's Python build, line search, memory, barrier and negative-density term), for the
planning-time benchmark.

Written as a numpy user would: basis values and gradients for every horizon state at once,
the metric's Jacobian by one einsum, the QP as scipy.sparse CSC matrices. The model
rollout with its sensitivities is a Python loop over time (each step depends on the last).

Reads a JSON case from stdin ({"model", "phi", "order", "lo", "hi", "wraps", "x0",
"steps", config...}; config's "negative_density_weight" is the resolved w_n, 0 or absent
for off) as written by the Rust benchmark, runs the closed loop for `steps`
control steps, and prints {"solve_seconds": [...], "cpu_seconds": [...], "first_control": [...],
"controls": [[...], ...]} on stdout (wall-clock and this thread's CPU time per plan step, and
every step's control).
"""
import json
import sys
import time

import clarabel
import numpy as np
import scipy.sparse as sp

G = 9.81


def step(model, x, u, jac):
    if model["name"] == "double-integrator":
        dt = model["dt"]
        h = 0.5 * dt * dt
        out = np.array([x[0] + dt * x[2] + h * u[0], x[1] + dt * x[3] + h * u[1],
                        x[2] + dt * u[0], x[3] + dt * u[1]])
        if not jac:
            return out, None, None
        A = np.eye(4)
        A[0, 2] = A[1, 3] = dt
        B = np.array([[h, 0], [0, h], [dt, 0], [0, dt]])
        return out, A, B
    dt, m, b, l = model["dt"], model["mass"], model["damping"], model["length"]
    c_damp = b / (m * l * l)
    s, c = np.sin(x[0]), np.cos(x[0])
    acc = (G * s - u[0] * c) / l - c_damp * x[1]
    w = x[1] + dt * acc
    v = x[3] + dt * u[0]
    out = np.array([x[0] + dt * w, w, x[2] + dt * v, v])
    if not jac:
        return out, None, None
    A = np.zeros((4, 4))
    A[1, 0] = dt * (G * c + u[0] * s) / l
    A[1, 1] = 1 - dt * c_damp
    A[0, 0] = 1 + dt * A[1, 0]
    A[0, 1] = dt * A[1, 1]
    A[2, 2] = A[3, 3] = 1
    A[2, 3] = dt
    B = np.zeros((4, 1))
    B[1, 0] = dt * (-c / l)
    B[0, 0] = dt * B[1, 0]
    B[3, 0] = dt
    B[2, 0] = dt * dt
    return out, A, B


class Basis:
    def __init__(self, lo, hi, wraps, K):
        self.lo, self.hi = np.array(lo), np.array(hi)
        self.L = self.hi - self.lo
        self.wraps = np.array(wraps)
        self.K = K
        n = len(lo)
        grids = np.meshgrid(*[np.arange(K + 1)] * n, indexing="ij")
        self.ks = np.stack([g.ravel() for g in grids], axis=1)
        self.inv_h = 1 / np.sqrt(np.prod(np.where(self.ks == 0, 1.0, 0.5) * self.L, axis=1))
        self.lam = (1 + np.sum(self.ks ** 2, axis=1)) ** (-(n + 1) / 2)

    def wrap(self, X):
        X = X.copy()
        for i in np.nonzero(self.wraps)[0]:
            X[:, i] = self.lo[i] + np.mod(X[:, i] - self.lo[i], self.L[i])
        return X

    def values_and_grads(self, X):
        """F (T x nk) and dF/dx (T x nk x n) for T points (2-D task spaces)."""
        X = self.wrap(X)
        w = np.pi / self.L
        k = np.arange(self.K + 1)
        arg = (X - self.lo)[:, :, None] * w[None, :, None] * k[None, None, :]  # T x n x K+1
        C, S = np.cos(arg), -np.sin(arg) * (w[None, :, None] * k[None, None, :])
        F = (C[:, 0, :, None] * C[:, 1, None, :]).reshape(len(X), -1) * self.inv_h
        g0 = (S[:, 0, :, None] * C[:, 1, None, :]).reshape(len(X), -1) * self.inv_h
        g1 = (C[:, 0, :, None] * S[:, 1, None, :]).reshape(len(X), -1) * self.inv_h
        return F, np.stack([g0, g1], axis=2)

    def values(self, X):
        X = self.wrap(X)
        arg = (X - self.lo)[:, :, None] * (np.pi / self.L)[None, :, None] * np.arange(self.K + 1)
        C = np.cos(arg)
        return (C[:, 0, :, None] * C[:, 1, None, :]).reshape(len(X), -1) * self.inv_h


class Planner:
    def __init__(self, case):
        self.model = case["model"]
        self.cfg = case["config"]
        self.basis = Basis(case["lo"], case["hi"], case["wraps"], case["order"])
        self.phi = np.array(case["phi"])
        self.m = 2 if self.model["name"] == "double-integrator" else 1
        self.umax = self.model["max_accel"]
        H = self.cfg["horizon"]
        self.plan = np.zeros(H * self.m)
        self.trust = self.cfg["trust_radius"]
        self.integral = np.zeros(len(self.phi))
        self.duration = 0.0
        self.last = None
        # whether a cost evaluated during the current plan step met negative density
        self.penalized = False

    def observe(self, t, x):
        f = self.basis.values(np.array([x[:2]]))[0]
        if self.last is not None:
            t0, f0 = self.last
            self.integral += 0.5 * (t - t0) * (f0 + f)
            self.duration += t - t0
        self.last = (t, f)

    def rollout(self, x0, plan, sens):
        H, sub, m = self.cfg["horizon"], self.cfg["substeps"], self.m
        N = H * sub
        nv = len(plan)
        X = np.empty((N + 1, 4))
        X[0] = x0
        S = np.zeros((N, 4, nv)) if sens else None
        prev = np.zeros((4, nv))
        U = plan.reshape(H, m)
        for t in range(N):
            knot = t // sub
            X[t + 1], A, B = step(self.model, X[t], U[knot], sens)
            if sens:
                cur = A @ prev
                cur[:, knot * m:(knot + 1) * m] += B
                S[t] = cur
                prev = cur
        return X, S

    def residuals(self, X, S, plan):
        dt = self.model["dt"]
        N = len(X) - 1
        t_h = N * dt
        t_total = self.duration + t_h
        q_eff = self.cfg["ergodic_weight"] * (t_total / t_h) ** 2
        P = X[1:, :2]
        sub = self.cfg["substeps"]
        F = self.basis.values(P)
        if S is not None:
            # the Jacobian at knot ends only, as the Rust planner samples it
            ends = np.arange(sub - 1, N, sub)
            _, dF = self.basis.values_and_grads(P[ends])
        c = (self.integral + dt * F.sum(axis=0)) / t_total
        w = np.sqrt(q_eff * self.basis.lam)
        r = [w * (c - self.phi)]
        wr = np.sqrt(self.cfg["control_weight"] * self.cfg["substeps"] * dt)
        r.append(wr * plan)
        # domain barrier on the non-wrapping task dimensions
        wb = np.sqrt(self.cfg["barrier_weight"])
        rows = []
        bars = []
        for d in range(2):
            if self.basis.wraps[d] or wb == 0:
                continue
            pad = self.cfg["barrier_margin"] * self.basis.L[d]
            lo, hi = self.basis.lo[d] + pad, self.basis.hi[d] - pad
            above, below = P[:, d] > hi, P[:, d] < lo
            bars.append(np.concatenate([wb * (P[above, d] - hi), wb * (lo - P[below, d])]))
            if S is not None:
                rows.append(np.concatenate([wb * S[above, d, :], -wb * S[below, d, :]]))
        r.append(np.concatenate(bars) if bars else np.zeros(0))
        # The negative-density term w_n dt sum_t max(0, -rho(x_t))^2, rho = F phi: every model
        # step in the cost, knot ends only (each standing for its knot) in the Jacobian pass.
        wn = self.cfg.get("negative_density_weight", 0.0)
        if wn > 0 and S is None:
            rho = F @ self.phi
            r.append(np.sqrt(wn * dt) * -rho[rho < 0])
            self.penalized = self.penalized or bool(np.any(rho < 0))
        if wn > 0 and S is not None:
            rho = F[ends] @ self.phi
            neg = rho < 0
            wk = np.sqrt(wn * dt * sub)
            r.append(wk * -rho[neg])
            grad_rho = np.einsum("tkd,k->td", dF[neg], self.phi)
            rows.append(-wk * np.einsum("td,tdv->tv", grad_rho, S[ends][neg, :2, :]))
        r = np.concatenate(r)
        if S is None:
            return r, None
        dc = dt * sub * np.einsum("tkd,tdv->kv", dF, S[ends, :2, :])
        Gm = [(w / t_total)[:, None] * dc, wr * np.eye(len(plan))]
        if rows:
            Gm.append(np.concatenate(rows))
        return r, np.vstack(Gm)

    def cost(self, x0, plan):
        X, _ = self.rollout(x0, plan, False)
        r, _ = self.residuals(X, None, plan)
        return float(r @ r)

    def plan_step(self, x0):
        start = time.perf_counter()
        m, H = self.m, self.cfg["horizon"]
        plan = np.concatenate([self.plan[m:], self.plan[-m:]])
        cost = self.cost(x0, plan)
        for _ in range(self.cfg["max_iterations"]):
            X, S = self.rollout(x0, plan, True)
            r, Gm = self.residuals(X, S, plan)
            P = sp.csc_matrix(np.triu(Gm.T @ Gm + 1e-9 * np.eye(len(plan))))
            q = Gm.T @ r
            nv = len(plan)
            # rows 2v and 2v+1 bound +d_v and -d_v, in the Rust planner's order
            A = sp.csc_matrix(np.kron(np.eye(nv), [[1.0], [-1.0]]))
            b = np.empty(2 * nv)
            b[0::2] = np.maximum(np.minimum(self.umax - plan, self.trust), 0)
            b[1::2] = np.maximum(np.minimum(self.umax + plan, self.trust), 0)
            settings = clarabel.DefaultSettings()
            settings.verbose = False
            settings.max_iter = 60
            solver = clarabel.DefaultSolver(P, q, A, b, [clarabel.NonnegativeConeT(2 * nv)], settings)
            sol = solver.solve()
            if str(sol.status) not in ("Solved", "AlmostSolved"):
                break
            d = np.array(sol.x)
            improved = False
            for alpha in (1.0, 0.5, 0.25):
                cand = np.clip(plan + alpha * d, -self.umax, self.umax)
                c = self.cost(x0, cand)
                if c < cost:
                    plan, cost, improved = cand, c, True
                    if alpha == 1.0:
                        self.trust = min(self.trust * 2, self.cfg["trust_radius"])
                    break
            if not improved:
                self.trust = max(self.trust * 0.5, 1e-3 * self.cfg["trust_radius"])
                break
        self.plan = plan
        return plan[:m].copy(), time.perf_counter() - start


def main():
    case = json.load(sys.stdin)
    p = Planner(case)
    x = np.array(case["x0"], float)
    t = 0.0
    p.observe(t, x)
    times = []
    cpu = []
    first = None
    controls = []
    penalized = 0
    for i in range(case["steps"]):
        c0 = time.thread_time_ns()
        p.penalized = False
        u, secs = p.plan_step(x)
        penalized += p.penalized
        cpu.append((time.thread_time_ns() - c0) * 1e-9)
        if first is None:
            first = u.tolist()
        times.append(secs)
        controls.append(u.tolist())
        for _ in range(case["config"]["substeps"]):
            x, _, _ = step(case["model"], x, u, False)
            t += case["model"]["dt"]
            p.observe(t, x)
    json.dump({"solve_seconds": times, "cpu_seconds": cpu, "first_control": first,
               "controls": controls, "steps_meeting_negative_density": penalized}, sys.stdout)


if __name__ == "__main__":
    main()
