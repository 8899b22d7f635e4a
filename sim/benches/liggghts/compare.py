#!/usr/bin/env python3
"""Runs LIGGGHTS 3.8 and the shovel DEM engine on the same settled beds and prints the ratio of
particle-steps per second, per case and thread count (MPI ranks for LIGGGHTS, threads for ours).

    python3 sim/benches/liggghts/compare.py [--quick] [--cases A,Ad,B,Bd] [--threads 1,2] [--ours-only]

Cases (as ../shared/reference/liggghts-anchor/RESULTS.md): A = 20,000 spheres, B = 100,000;
"d" = the dense bed (settled frictionless, benchmarked with the full model). LIGGGHTS settles each
bed once (cached under target/liggghts-bench/) and writes the positions; both engines then start
from those positions, warm up, and time the same number of steps. Our engine runs with sjkr (the
same model) and again with JKR in its place. --quick settles and times far fewer steps (beds not
fully at rest: a smoke run, not the figures). Our thread counts run in one process, their timed steps
in --rounds alternating rounds, so that a busy neighbour on a shared host slows both alike and the
speed-up is paired (LIGGGHTS' ranks are separate runs). Output lines:

    ratio case=A threads=1 model=sjkr ours=5.1e6 liggghts=2.4e6 ratio=2.12 best_round_ratio=2.15
    speedup case=A engine=ours model=sjkr threads=2 speedup=1.9 best_round_speedup=1.95 median_round_speedup=1.91
    ceiling case=A model=sjkr threads=2 host_speedup=1.93 best_round_host_speedup=1.97 efficiency=0.98
        median_round_host_speedup=1.94 median_round_efficiency=0.98

The speed-up is given over all timed steps and, as best_round_speedup, between each thread count's
fastest round (LIGGGHTS times its steps in as many runs as we have rounds): a host that takes time
from its guests' cores slows a two-thread round whenever it takes either core, so whole-run figures
swing from run to run; the fastest rounds are the rates when it took none. median_round_speedup
divides the two thread counts' rates round by round (taken seconds apart) and takes the median over
the rounds: a slow spell spanning a round divides out, a spike on one side moves it by one rank.
It is the figure to read on a noisy host (more --rounds: shorter rounds, paired more finely).

The ceiling line bounds the speed-up by the host itself: in every round our bench also steps two
one-thread copies of the bed side by side, sharing nothing (`--ceiling`), so host_speedup is what
two of our one-thread runs get from the two vCPUs in the same minutes, and efficiency = speedup /
host_speedup is the part of the shortfall the code's own (the rest is the host's: a vCPU taken or
slowed, the two cores' shared cache and memory).
"""
import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]

# name: (counts, settle steps, frictionless settle, warm, bench steps)
FULL = {
    "A": ((25, 20, 40), 30000, False, 500, 5000),
    "Ad": ((25, 20, 40), 20000, True, 500, 5000),
    "B": ((50, 50, 40), 20000, False, 200, 2000),
    "Bd": ((50, 50, 40), 20000, True, 200, 2000),
}
QUICK = {
    "A": ((25, 20, 40), 3000, False, 100, 500),
    "Ad": ((25, 20, 40), 3000, True, 100, 500),
    "B": ((50, 50, 40), 2000, False, 50, 200),
    "Bd": ((50, 50, 40), 2000, True, 50, 200),
}


def sh(cmd, cwd, log):
    with open(log, "w") as f:
        r = subprocess.run(cmd, cwd=cwd, stdout=f, stderr=subprocess.STDOUT)
    if r.returncode != 0:
        sys.exit(f"compare.py: {' '.join(map(str, cmd))} failed (exit {r.returncode}); see {log}")


def liggghts_rate(log):
    """particle-steps/s of the timed runs in a LIGGGHTS log (every run after the warm-up): over
    all of them, and of the fastest."""
    m = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms", Path(log).read_text())
    if len(m) < 2:
        sys.exit(f"compare.py: no timed 'Loop time' line after the warm-up in {log}")
    runs = [(float(t), int(steps) * int(atoms)) for t, _, steps, atoms in m[1:]]
    return sum(w for _, w in runs) / sum(t for t, _ in runs), max(w / t for t, w in runs)


def mpirun(np_):
    return ["mpirun", "--allow-run-as-root", "-np", str(np_), "liggghts"]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--cases", default="A,Ad,B,Bd")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--models", default="sjkr,jkr")
    ap.add_argument("--rounds", type=int, default=10,
                    help="rounds our thread counts' timed steps alternate in (paired speed-up); "
                         "LIGGGHTS runs its timed steps in as many runs")
    ap.add_argument("--ours-only", action="store_true",
                    help="skip LIGGGHTS' timed runs (it still settles a bed not yet cached): our rates, "
                         "speed-ups and the host's ceiling only")
    a = ap.parse_args()
    table = QUICK if a.quick else FULL
    threads = [int(t) for t in a.threads.split(",")]
    if not shutil.which("liggghts") or not shutil.which("mpirun"):
        if os.geteuid() == 0 and shutil.which("apt-get"):
            subprocess.run(["apt-get", "install", "-y", "liggghts"], check=True,
                           env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"})
        else:
            sys.exit("compare.py: needs LIGGGHTS 3.8 (Debian: apt-get install liggghts)")
    subprocess.run(["cargo", "bench", "-p", "shovel-sim", "--bench", "bed", "--no-run"], cwd=ROOT, check=True)
    work = ROOT / "target" / "liggghts-bench"
    rates, best, rounds = {}, {}, {}
    for case in a.cases.split(","):
        counts, nsettle, frictionless, warm, steps = table[case]
        d = work / f"{case}-{nsettle}"
        d.mkdir(parents=True, exist_ok=True)
        for f in ("settle.in", "bench.in", "common_material.in"):
            shutil.copy(HERE / f, d / f)
        dump = d / f"{case}_settled.dump"
        if not dump.exists() or not (d / f"{case}_settled.restart").exists():
            print(f"settling {case} with LIGGGHTS ({nsettle} steps, 2 ranks)...", flush=True)
            v = ["-var", "NX", str(counts[0]), "-var", "NY", str(counts[1]), "-var", "NZ", str(counts[2]),
                 "-var", "NAME", case, "-var", "NSETTLE", str(nsettle)]
            if frictionless:
                v += ["-var", "MU", "0.0", "-var", "MUR", "0.0"]
            sh(mpirun(2) + v + ["-log", "log.settle", "-in", "settle.in"], d, d / "screen.settle")
        for t in [] if a.ours_only else threads:
            log = d / f"log.bench_np{t}"
            # The same rounds as ours, each a LIGGGHTS run of its own (its fastest is its best round).
            sh(mpirun(t) + ["-var", "NAME", case, "-var", "NWARM", str(warm), "-var", "NBENCH", str(steps),
                            "-var", "NROUNDS", str(a.rounds), "-var", "NROUND", str(steps // a.rounds),
                            "-log", log.name, "-in", "bench.in"], d, d / f"screen.bench_np{t}")
            rates[(case, "liggghts", "sjkr", t)], best[(case, "liggghts", "sjkr", t)] = liggghts_rate(log)
        for model in a.models.split(","):
            # All thread counts in one process, their timed steps in alternating rounds (paired).
            out = subprocess.run(
                ["cargo", "bench", "-q", "-p", "shovel-sim", "--bench", "bed", "--",
                 "--counts", ",".join(map(str, counts)), "--dump", str(dump), "--cohesion", model,
                 "--warm", str(warm), "--steps", str(steps), "--threads", ",".join(map(str, threads)),
                 "--rounds", str(a.rounds), "--label", case]
                + (["--ceiling"] if threads[:1] == [1] and 2 in threads else []),
                cwd=ROOT, capture_output=True, text=True)
            if out.returncode != 0:
                sys.exit(f"compare.py: our bench failed: {out.stderr}")
            for line in (l for l in out.stdout.splitlines() if l.startswith(("ours ", "ceiling "))):
                print(line, flush=True)
                kv = dict(x.split("=", 1) for x in line.split()[1:])
                key = (case, "ours", model, int(kv["threads"])) if line.startswith("ours ") else (case, "ceiling", model)
                rates[key] = float(kv["particle_steps_per_s"])
                best[key] = float(kv["best_round_particle_steps_per_s"])
                rounds[key] = [float(r) for r in kv["round_rates"].split(",")]
        for t in [] if a.ours_only else threads:
            lg, lgb = rates[(case, "liggghts", "sjkr", t)], best[(case, "liggghts", "sjkr", t)]
            print(f"liggghts label={case} ranks={t} particle_steps_per_s={lg:.4e} "
                  f"best_round_particle_steps_per_s={lgb:.4e}", flush=True)
            for model in a.models.split(","):
                o, ob = rates[(case, "ours", model, t)], best[(case, "ours", model, t)]
                print(f"ratio case={case} threads={t} model={model} ours={o:.3e} liggghts={lg:.3e} ratio={o / lg:.2f} "
                      f"best_round_ratio={ob / lgb:.2f}", flush=True)
        if len(threads) > 1:
            t0, t1 = threads[0], threads[-1]
            engines = (("ours", a.models.split(",")),) + (() if a.ours_only else (("liggghts", ["sjkr"]),))
            for eng, models in engines:
                for model in models:
                    k0, k1 = (case, eng, model, t0), (case, eng, model, t1)
                    paired = (f" median_round_speedup={paired_median(rounds[k1], rounds[k0]):.2f}"
                              if k0 in rounds else "")
                    print(f"speedup case={case} engine={eng} model={model} threads={t1} "
                          f"speedup={rates[k1] / rates[k0]:.2f} best_round_speedup={best[k1] / best[k0]:.2f}{paired}", flush=True)
            for model in (m for m in a.models.split(",") if (case, "ceiling", m) in rates):
                k0, k1, kc = (case, "ours", model, 1), (case, "ours", model, 2), (case, "ceiling", model)
                host = rates[kc] / rates[k0]
                print(f"ceiling case={case} model={model} threads=2 host_speedup={host:.2f} "
                      f"best_round_host_speedup={best[kc] / best[k0]:.2f} "
                      f"efficiency={rates[k1] / rates[k0] / host:.2f} "
                      f"median_round_host_speedup={paired_median(rounds[kc], rounds[k0]):.2f} "
                      f"median_round_efficiency={paired_median(rounds[k1], rounds[kc]):.2f}", flush=True)


def paired_median(num, den):
    """The median over rounds of num[r] / den[r]: rates of the same round, seconds apart, so a
    slow spell of the host that spans a round divides out, and a spike that hits one side of a round
    moves the median by one rank only."""
    q = sorted(n / d for n, d in zip(num, den))
    m = len(q) // 2
    return q[m] if len(q) % 2 else (q[m - 1] + q[m]) / 2


if __name__ == "__main__":
    main()
