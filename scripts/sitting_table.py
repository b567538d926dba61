#!/usr/bin/env python3
"""The table of a bench sitting (scripts/bench_sitting.sh): per scene and thread count, the
medians over the rounds of Granaria, the second column and LAMMPS (particle-steps/s), the
ratio to LAMMPS per round, Granaria's 2-thread speed-up per round (granaria bench's: the
median of its own three 1-against-2-thread ratios) and, from the main column's --cpu-capacity,
the 2-thread rate against the summed rates of one thread pinned to each CPU, with those CPUs'
rates. Usage: sitting_table.py ROUNDS."""
import re
import statistics
import sys


def granaria(path):
    """scene -> {threads: (particle-steps/s, speed-up)} from a `granaria bench` table; its
    --cpu-capacity lines under "capacity" (scene -> 2-thread figure) and "pinned" (scene -> text)."""
    rows = {"capacity": {}, "pinned": {}}
    try:
        for line in open(path):
            f = line.split()
            if len(f) > 7 and f[0] in ("hard-noslip", "hard", "adhe") and f[1] in ("1", "2"):
                rows.setdefault(f[0], {})[int(f[1])] = (float(f[4]), float(f[6]))
            m = re.match(r"^  (\S+), 2 threads: ([0-9.]+)$", line)
            if m:
                rows["capacity"][m.group(1)] = float(m.group(2))
            m = re.match(r"^(\S+), 1 thread pinned \(median particle-steps/s\): (.*)$", line)
            if m:
                rows["pinned"][m.group(1)] = m.group(2).strip()
    except FileNotFoundError:
        pass
    return rows


def lammps(path):
    try:
        return float(open(path).read().split()[-1])
    except (FileNotFoundError, ValueError, IndexError):
        return None


def main():
    rounds = range(1, int(sys.argv[1]) + 1)
    g = [granaria(f"/tmp/sit_g_{r}.txt") for r in rounds]
    g0 = [granaria(f"/tmp/sit_g0_{r}.txt") for r in rounds]
    print("| scene | threads | Granaria | second column | LAMMPS | ratio to LAMMPS per round |")
    print("|---|---|---|---|---|---|")
    med = lambda v: statistics.median(v) / 1e6 if v else float("nan")
    for sc in ("hard-noslip", "hard", "adhe"):
        lc = "adhe" if sc == "adhe" else "hard"
        for th in (1, 2):
            a = [x[sc][th][0] for x in g if sc in x and th in x[sc]]
            b = [x[sc][th][0] for x in g0 if sc in x and th in x[sc]]
            ls = [lammps(f"/tmp/sit_l_{r}_{th}_{lc}.txt") for r in rounds]
            ratio = [x[sc][th][0] / l for x, l in zip(g, ls) if l and sc in x and th in x[sc]]
            lv = [l for l in ls if l]
            print(f"| {sc} | {th} | {med(a):.2f} M | {med(b):.2f} M | {med(lv):.2f} M | "
                  + " / ".join(f"{x:.2f}" for x in ratio) + " |")
    for sc in ("hard-noslip", "hard", "adhe"):
        sp = [x[sc][2][1] for x in g if sc in x and 2 in x[sc]]
        sp0 = [x[sc][2][1] for x in g0 if sc in x and 2 in x[sc]]
        print(f"{sc} 2-thread speed-up per round: " + " / ".join(f"{x:.2f}" for x in sp)
              + "; second column: " + " / ".join(f"{x:.2f}" for x in sp0))
    for sc in ("hard-noslip", "hard", "adhe"):
        cap = [x["capacity"][sc] for x in g if sc in x["capacity"]]
        if cap:
            print(f"{sc} 2 threads against the two pinned CPUs' summed rates, per round: "
                  + " / ".join(f"{x:.3f}" for x in cap) + " (pinned: "
                  + "; ".join(x["pinned"].get(sc, "?") for x in g) + ")")


if __name__ == "__main__":
    main()
