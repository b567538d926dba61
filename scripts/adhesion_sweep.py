#!/usr/bin/python3
"""How much adhesion does the paper's 21.93% ADHE delay need? (issue 7)

Surface energy sweep on the reduced 1000-sphere silo of the trade study (scripts/tradeoff.py:
same B, b, size classes and protocol; ADHE material, jkr + thornton_adhesive, 0.5 dt_c of
HARD, 2 ms re-equilibration with the shutter closed, walls adhesive with the particles' gamma
unless stated). For each point: the paper's measure, the relative difference of discharged
mass at the moment HARD (same protocol, no adhesion) reaches 50%, (F_HARD - F_X) / F_HARD, and
its maximum over HARD's 10-90% window; t_50 and the exit reason.

  /usr/bin/python3 scripts/adhesion_sweep.py [--out DIR] [--granaria build/granaria]
      [--gammas 0.01,0.1,...] [--seeds 1,2,3] [--report-only]

Writes DIR/report.md (a table) and DIR/sweep.png; runs that finished are reused.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import tradeoff as T  # noqa: E402  (the study's scene template, runner and curve helpers)

FRAC = 0.5  # ADHE's step: 0.5 dt_c of HARD (Table 3)


def sweep_point(gamma, seed, law=T.JKR_TA, walls=None):
    """walls: None = adhesive with the particles' gamma, else the walls' own gamma."""
    if gamma == 0.0:
        p = T.point("sweep", FRAC, seed=seed, open_at=0.002)  # HARD, same protocol
        p["id"] = "hard_ref_s%d" % seed
    else:
        p = T.point("sweep", FRAC, law=law, gamma=gamma, seed=seed, open_at=0.002,
                    material="ADHE")
        p["id"] = "g%g_%s_s%d%s" % (gamma, law[1], seed,
                                    "" if walls is None else "_wallg%g" % walls)
    p["walls"] = walls
    return p


def run(p, args, cfg_dir, run_dir):
    cfg = T.write_config(p, cfg_dir)
    if p["walls"] is not None:  # wall surface energy (docs/config.md, silo.surface_energy)
        text = cfg.read_text().replace('shutter = true', 'shutter = true\nsurface_energy = %r'
                                       % p["walls"])
        cfg.write_text(text)
    return T.run_point(p, args, cfg_dir, run_dir)


def measure(r, ref):
    """The paper's difference at HARD's t_50 and its max over HARD's 10-90% (both in %)."""
    if r is None or ref is None or "F" not in r:
        return None, None
    t50 = T.t_at(ref, 0.5)
    a, b = T.t_at(ref, 0.1), T.t_at(ref, 0.9)
    d50 = 100.0 * (T.F_at(ref, t50) - T.F_at(r, t50)) / T.F_at(ref, t50)
    tg = np.linspace(a, b, 2001)
    fr = T.F_at(ref, tg)
    d = 100.0 * (fr - T.F_at(r, tg)) / fr
    return float(d50), float(d[np.argmax(np.abs(d))])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="/work/tradeoff-runs/adhesion_sweep")
    ap.add_argument("--granaria", default=str(T.REPO / "build" / "granaria"))
    ap.add_argument("--gammas", default="0.01,0.03,0.1,0.3,1.0")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--mechanisms", default="",
                    help="gammas at which to add non-adhesive walls and jkr + mindlin_noslip")
    ap.add_argument("--report-only", action="store_true")
    args = ap.parse_args()
    out = Path(args.out)
    cfg_dir, run_dir = out / "configs", out / "runs"
    cfg_dir.mkdir(parents=True, exist_ok=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    gammas = [float(g) for g in args.gammas.split(",") if g]
    seeds = [int(s) for s in args.seeds.split(",") if s]
    mech = [float(g) for g in args.mechanisms.split(",") if g]
    pts = []
    for s in seeds:
        pts.append(sweep_point(0.0, s))
        pts += [sweep_point(g, s) for g in gammas]
        for g in mech:
            pts.append(sweep_point(g, s, walls=0.0))
            pts.append(sweep_point(g, s, law=T.JKR_NS))
    if not args.report_only:
        for p in pts:
            run(p, args, cfg_dir, run_dir)
    res = {p["id"]: T.load(p, run_dir) for p in pts}
    lines = ["# Surface energy sweep, reduced 1000-sphere silo (scripts/adhesion_sweep.py)\n",
             "ADHE material and protocol at 0.5 dt_c of HARD; difference of discharged mass "
             "against HARD of the same packing and protocol, (F_HARD - F) / F_HARD, at HARD's "
             "t_50 and its largest value over HARD's 10-90% window. The paper: 21.93% at "
             "gamma = 0.01 J/m^2.\n",
             "| seed | gamma (J/m^2) | tangential | walls | exit | t_50 (s) | at HARD t_50 (%) "
             "| max 10-90% (%) | wall (s) |", "|---|---|---|---|---|---|---|---|---|"]
    plot = {}
    for p in pts:
        r = res[p["id"]]
        ref = res["hard_ref_s%d" % p["seed"]]
        d50, dmax = measure(r, ref) if p["gamma"] > 0 else (0.0, 0.0)
        t50 = T.t_at(r, 0.5) if r else None
        walls = "-" if p["gamma"] == 0 else ("adhesive" if p["walls"] is None
                                              else "gamma %g" % p["walls"])
        lines.append("| %d | %g | %s | %s | %s | %s | %s | %s | %s |" % (
            p["seed"], p["gamma"], p["tangential"], walls, r["status"] if r else "missing",
            T.fmt(t50, "%.4f"), T.fmt(d50), T.fmt(dmax),
            T.fmt(r["summary"]["wall_s"], "%.0f") if r else "-"))
        if p["walls"] is None and p["tangential"] in ("thornton_adhesive", "mindlin_deresiewicz") \
                and d50 is not None:
            plot.setdefault(p["seed"], []).append((max(p["gamma"], 1e-3), d50))
    (out / "report.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(5, 3.5))
        for s, xy in sorted(plot.items()):
            xy.sort()
            ax.semilogx([x for x, _ in xy], [y for _, y in xy], "o-", label="seed %d" % s)
        ax.axhline(21.93, color="k", ls="--", lw=0.8, label="paper, gamma = 0.01")
        ax.axvline(0.01, color="grey", ls=":", lw=0.8)
        ax.set_xlabel("surface energy gamma (J/m$^2$); 0 plotted at 1e-3")
        ax.set_ylabel("HARD - ADHE at HARD's t$_{50}$ (%)")
        ax.legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "sweep.png", dpi=120)
    except ImportError:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
