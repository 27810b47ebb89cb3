#!/usr/bin/env python3
"""Projected wall time per step of a decomposed 256³ / 512³ run on a cluster (issue 16).

A model, stated in full, fed with what `scripts/decomposition-timings.sh` measured on a
2-core host (the arguments); nothing here is a measurement of a cluster.

Per rank (one rank per node, `threads` cores each, one domain):
  compute  t_c = c · (n_own + n_ghost) / (threads · e)
           c      measured core-seconds per held particle-step (owned or ghost: a ghost's
                  rows run in the pair passes like an owned particle's), at 64³;
           e      the node's thread efficiency (an assumption: 0.8);
  halo     slabs (built): n_ghost / n_own = 2 r_list R / n (n particles per side,
           r_list = (κ + skin) Δx in particles); cubes by recursive bisection (not
           built): (1 + 2 r_list / s)³ − 1 with s = n / R^(1/3);
  network  t_n = m · α + bytes / B per step, α = 2 µs a message (latency), B = 10 GB/s a
           node (an HDR100-class link); bytes = ghost fields (v, ρ, α: 5 f64 a ghost
           a step) + migrations (9 f64 a ghost, every `rebuild_every` steps); messages m:
           the step's 7 small all-gathers (2 log2 R α each) and 3 ghost exchanges
           (a length all-to-all, log2 R α, and 2 neighbour messages for slabs, 6 for
           cubes).
Usage: decomposition-projection.py C_US [E] [REBUILD_EVERY]
  C_US  core-µs per held particle-step (from the timings' ranks row at 64³)
"""
import math
import sys

c = float(sys.argv[1]) * 1e-6 if len(sys.argv) > 1 else 5.9e-6
e = float(sys.argv[2]) if len(sys.argv) > 2 else 0.8
rebuild_every = float(sys.argv[3]) if len(sys.argv) > 3 else 2.0
threads = 32
r_list = 3.3  # (κ + skin) Δx, κ = 3, skin 0.3 Δx
alpha, bw = 2e-6, 10e9


def ghosts(n, ranks, shape):
    if ranks == 1:
        return 0.0
    if shape == "slabs":
        w = n / ranks
        return math.inf if w < r_list else 2 * r_list / w
    s = n / ranks ** (1 / 3)
    return (1 + 2 * r_list / s) ** 3 - 1


def step(n, ranks, shape):
    own = n**3 / ranks
    g = ghosts(n, ranks, shape)
    if math.isinf(g):
        return None
    ng = g * own
    t_c = c * (own + ng) / (threads * e)
    lg = math.log2(ranks) if ranks > 1 else 0
    neighbours = 2 if shape == "slabs" else 6
    msgs = 7 * 2 * lg + 3 * (lg + neighbours) if ranks > 1 else 0
    byts = 8 * ng * (5 + 9 / rebuild_every)
    t_n = msgs * alpha + byts / bw
    return t_c, t_n, g, byts


def table(title, rows, weak):
    print(f"\n{title}")
    print("| N | nodes R | shape | ghosts/owned | compute (s) | network (s) | step (s) | speed-up | efficiency | MB a node a step |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n, ranks, shape in rows:
        r = step(n, ranks, shape)
        if r is None:
            print(f"| {n}³ | {ranks} | {shape} | – (slab {n / ranks:.1f} Δx < r_list) | – | – | – | – | – | – |")
            continue
        t_c, t_n, g, byts = r
        t = t_c + t_n
        # One node with the whole run (strong) or with one node's share (weak).
        one = c * n**3 / (threads * e) / (ranks if weak else 1)
        sp = one / t * (ranks if weak else 1)
        print(f"| {n}³ | {ranks} | {shape} | {g:.2f} | {t_c:.3f} | {t_n:.4f} | {t:.3f} | {sp:.1f} | {sp / ranks:.2f} | {byts / 1e6:.1f} |")


print(f"c = {c * 1e6:.2f} core-µs per held particle-step, e = {e}, {threads} threads a node,"
      f" r_list = {r_list} Δx, α = {alpha * 1e6:.0f} µs, B = {bw / 1e9:.0f} GB/s,"
      f" a rebuild every {rebuild_every:g} steps")
strong = [(n, r, sh) for n in (256, 512) for sh in ("slabs", "cubes") for r in (1, 16, 32, 64)]
table("Strong scaling (speed-up against one node holding the whole run)", strong, False)
# Weak: ≈ 8.4 M particles a node (256³ on 2 nodes, 512³ on 16).
weak = [(n, r, sh) for sh in ("slabs", "cubes") for n, r in ((256, 2), (406, 8), (512, 16), (645, 32), (812, 64))]
table("Weak scaling (≈ 8.4 M particles a node; efficiency: one node's share alone / the step)", weak, True)
