"""Hand-eye benchmark on synthetic data with known truth: per method the rotation and translation error
of the solved transform, medians over seeds, for both set-ups.

    python -m calibration.bench --seeds 5 --samples 20
    mkdir /tmp/base && git archive main | tar -x -C /tmp/base   # the code to compare with
    taskset -c 0,1 python -m calibration.bench --speed --baseline-tree /tmp/base

``--speed`` times ``solve`` (reading the set, detection, every method, leave-one-out) on one synthetic
20-sample set, each run in a fresh process, with the BLAS library's default threads and with one, and (this
tree) with one solve worker instead of one per CPU (no threads, no forked processes); ``--baseline-tree`` runs
the same on the same data with the code of another checkout (the path before a change) side by side and prints
how far apart their leave-one-out figures are. Medians and the load average: the machine may be shared and its
timings noisy. ``wall_s`` is the solve's own time (reading the set included, imports not), ``cpu_s`` its CPU
time and that of the processes it forks; ``import_s`` the imports before it and ``process_s`` the whole fresh
process of that timing script. A cold run detects every image (an empty detection cache), a warm one finds
every detection cached. Then the command itself, ``deftrack-calibrate solve SET --out FILE``
(``calibration.cli.main``, as its console script runs it: every import it makes, the table and the file
written), in fresh processes with a cold cache, this tree's and the baseline's alternately: wall and CPU time
of the whole process, median and fastest.

Data: rendered views of the 10 x 7 ChArUco board (640 x 480, image noise putting corners about 0.2 px
RMS off), robot poses with 0.05 mm / 0.01 deg noise per axis.

The ``cramer-rao`` row is the RMS error length no unbiased estimator can beat on those views (the inverse
Fisher information of the joint model at the true transforms, see ``calibration.solvers.uncertainty``).
The refinement's ratio to it is an average over seeds of (error / bound)^2, printed with its standard
error: the expectation is at least 1 for an unbiased estimator, but one seed's squared error scatters by
about its own size, so five seeds' ratio scatters by about +-0.25; a figure below 1 by that much is chance.
How far the refinement can lead the closed forms is set by how far they sit above it: at this noise the
robot's 0.01 deg per sample, seen 0.35-0.55 m away, dominates, and the bound is about 0.1 mm.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from calibration.dataset import load_dataset
from calibration.detect import BoardDetector
from calibration.solve import ALL_METHODS, SolveOptions, detect_samples, solve_dataset
from calibration.solvers import NoiseModel, pixel_sigma_from_pnp, uncertainty
from calibration.synthetic import SyntheticSpec, make_synthetic_dataset
from deftrack.core.transforms import transform_error

BOUND = "cramer-rao"


def run(setups: tuple[str, ...], seeds: int, samples: int, noise_sigma: float, robot_noise_mm: float,
        robot_noise_deg: float) -> dict:
    """{setup: {method: (n, 2) array of (translation mm, rotation deg) errors}}, the Cramer-Rao bound per
    seed under ``BOUND`` (the RMS error length no unbiased estimator can beat on those views), and timing."""
    out: dict = {}
    for setup in setups:
        errs: dict[str, list] = {m: [] for m in ALL_METHODS}
        for seed in range(seeds):
            with tempfile.TemporaryDirectory() as tmp:
                spec = SyntheticSpec(setup=setup, samples=samples, seed=1000 + seed, noise_sigma=noise_sigma,
                                     robot_noise_m=robot_noise_mm / 1000.0, robot_noise_deg=robot_noise_deg)
                cell = make_synthetic_dataset(Path(tmp), spec)
                t0 = time.perf_counter()
                dataset = load_dataset(tmp)
                report = solve_dataset(dataset, SolveOptions(leave_one_out=False))
                out.setdefault("solve_s", []).append(time.perf_counter() - t0)
                detector = BoardDetector(dataset.board, dataset.intrinsics)
                _, obs, _ = detect_samples(dataset, detector, SolveOptions())
            Y_true = cell.T_flange_board if setup == "eye_to_hand" else cell.T_base_board
            noise = NoiseModel(pixel_sigma_from_pnp(obs, detector.project), robot_noise_mm / 1000.0, robot_noise_deg)
            errs.setdefault(BOUND, []).append(uncertainty(obs, cell.X, Y_true, detector.project, noise, setup))
            for name, m in report.methods.items():
                if m.error:
                    errs[name].append((np.nan, np.nan))
                    continue
                dt, dr = transform_error(m.X, cell.X)
                errs[name].append((dt * 1000.0, dr))
        out[setup] = {k: np.array(v) for k, v in errs.items()}
    return out


#: One timed solve, run in a fresh interpreter with the tree under test first on the path; argv[3], when
#: given, is the number of threads (``SolveOptions.workers``, which older trees do not have).
_TIMED_SOLVE = """
import json, os, sys, time
t_start = time.perf_counter()
import numpy as np
import calibration.solve as solve_module
from calibration.dataset import load_dataset
from calibration.solve import SolveOptions, solve_dataset
from deftrack.core.transforms import transform_error
phases = {"detect_s": 0.0, "loo_s": 0.0}
def timed(name, fn):
    # The solve looks both up in its module when it calls them: wall time of each, the call unchanged.
    def call(*args, **kwargs):
        t = time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            phases[name] += time.perf_counter() - t
    return call
solve_module.detect_samples = timed("detect_s", solve_module.detect_samples)
solve_module.add_leave_one_out = timed("loo_s", solve_module.add_leave_one_out)
def cpu_s():
    # This process's and its waited-for children's (a solve's forked workers) user and system time.
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system
t0, c0 = time.perf_counter(), cpu_s()
dataset = load_dataset(sys.argv[1])
options = SolveOptions() if len(sys.argv) < 4 else SolveOptions(workers=int(sys.argv[3]))
report = solve_dataset(dataset, options)
wall, cpu = time.perf_counter() - t0, cpu_s() - c0
dt, dr = transform_error(report.X, np.array(json.loads(sys.argv[2])))
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "import_s": t0 - t_start, "method": report.method,
                  "error_mm": dt * 1000.0, "error_deg": dr, "loo_px": report.best.loo_rms_px, **phases,
                  "loo_all": {k: m.loo_rms_px for k, m in report.methods.items()}}))
"""


def speed(trees: dict[str, Path], repeats: int, samples: int) -> dict:
    """{(label, blas threads, solve threads, detection cache): [one dict per run]}: ``solve`` with
    leave-one-out (reading the set included) on one synthetic set. The tree ``this`` runs also with one
    solve thread and with its detection cache warm (a cold cache is an empty folder every run)."""
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "set"
        cell = make_synthetic_dataset(data, SyntheticSpec(setup="eye_to_hand", samples=samples, seed=1000))
        truth = json.dumps(cell.X.tolist())
        variants = [(label, threads, "auto", "cold" if label == "this" else "-") for label in trees
                    for threads in ("default", "1")]
        variants[2:2] = [("this", "1", "1", "cold"), ("this", "1", "auto", "warm")]
        warm_dir = Path(tmp) / "warm_cache"
        for k in range(repeats):
            # Interleaved, and each round in another order, so that a burst of load on the shared machine
            # or the place in the round (the first run after another process) favours no variant.
            for label, threads, workers, cache in variants[k % len(variants):] + variants[:k % len(variants)]:
                env = dict(os.environ, PYTHONPATH=str(trees[label]))
                if threads == "1":
                    env.update(OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
                # A folder of its own for every cold run (one per round and variant: a folder shared by the
                # variants of a round would make all but the first warm).
                cold_dir = Path(tmp) / f"cold_cache_{k}_{label}_{threads}_{workers}"
                env["DEFTRACK_CACHE_DIR"] = str(warm_dir if cache == "warm" else cold_dir)
                argv = [str(data), truth] + ([] if workers == "auto" else [workers])
                if cache == "warm" and not warm_dir.exists():
                    subprocess.run([sys.executable, "-c", _TIMED_SOLVE, *argv], env=env, check=True,
                                   capture_output=True, text=True, timeout=600, cwd=tmp)
                # Run from the data folder: "python -c" puts the working folder first on the path.
                t_process = time.perf_counter()
                run = subprocess.run([sys.executable, "-c", _TIMED_SOLVE, *argv], env=env, check=True,
                                     capture_output=True, text=True, timeout=600, cwd=tmp)
                result = json.loads(run.stdout.strip().splitlines()[-1])
                # The whole process as a user's command pays it: interpreter start, imports, solve, exit.
                result["process_s"] = time.perf_counter() - t_process
                out.setdefault((label, threads, workers, cache), []).append(result)
    return out


#: ``deftrack-calibrate solve`` as its console script runs it (argv[1:] its arguments), in a fresh process.
_CLI_SOLVE = "import sys; from calibration.cli import main; sys.exit(main(sys.argv[1:]))"


def command_speed(trees: dict[str, Path], repeats: int, samples: int) -> dict:
    """{label: [(wall s, CPU s) per run]}: the whole ``deftrack-calibrate solve`` process on one synthetic set
    (the one :func:`speed` times), cold detection cache, the trees alternately (each round in another order)."""
    out: dict = {}
    labels = list(trees)
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "set"
        make_synthetic_dataset(data, SyntheticSpec(setup="eye_to_hand", samples=samples, seed=1000))
        for k in range(repeats):
            for label in labels[k % len(labels):] + labels[:k % len(labels)]:
                env = dict(os.environ, PYTHONPATH=str(trees[label]),
                           DEFTRACK_CACHE_DIR=str(Path(tmp) / f"cold_cache_{k}_{label}"))
                before = os.times()
                t0 = time.perf_counter()
                subprocess.run([sys.executable, "-c", _CLI_SOLVE, "solve", str(data), "--out",
                                str(Path(tmp) / f"calib_{k}_{label}.yaml")], env=env, check=True,
                               capture_output=True, text=True, timeout=600, cwd=tmp)
                wall = time.perf_counter() - t0
                after = os.times()
                cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
                out.setdefault(label, []).append((wall, cpu))
    return out


def print_command_speed(res: dict, samples: int) -> None:
    print(f"\ndeftrack-calibrate solve SET --out FILE, the whole process ({samples} samples, leave-one-out, cold "
          f"detection cache), {len(next(iter(res.values())))} fresh processes each, alternately")
    print(f"{'code':<10}{'process_s':>10}{'fastest':>9}{'cpu_s':>7}")
    for label, runs in res.items():
        wall, cpu = np.array(runs).T
        print(f"{label:<10}{np.median(wall):>10.2f}{wall.min():>9.2f}{np.median(cpu):>7.2f}")


def print_speed(res: dict, samples: int, load_before: tuple, load_after: tuple) -> None:
    cpus = len(os.sched_getaffinity(0))
    print(f"solve with leave-one-out, {samples} synthetic samples (eye_to_hand), reading the set included; medians "
          f"over {len(next(iter(res.values())))} runs, each in a fresh process, on {cpus} CPU(s)")
    print(f"load average (1, 5, 15 min) before {', '.join(f'{v:.2f}' for v in load_before)}, after "
          f"{', '.join(f'{v:.2f}' for v in load_after)}")
    print(f"{'code':<10}{'blas':>8}{'threads':>8}{'cache':>6}{'wall_s':>8}{'cpu_s':>7}{'min_wall':>9}{'detect_s':>9}"
          f"{'loo_s':>7}{'import_s':>9}{'process_s':>10}{'min_proc':>9}{'chosen':>10}{'loo_px':>8}{'err_mm':>8}"
          f"{'err_deg':>8}")
    for (label, threads, workers, cache), runs in res.items():
        med = {k: float(np.median([r.get(k, np.nan) for r in runs]))
               for k in ("wall_s", "cpu_s", "detect_s", "loo_s", "import_s", "process_s", "loo_px", "error_mm",
                         "error_deg")}
        print(f"{label:<10}{threads:>8}{workers:>8}{cache:>6}{med['wall_s']:>8.2f}{med['cpu_s']:>7.2f}"
              f"{min(r['wall_s'] for r in runs):>9.2f}{med['detect_s']:>9.2f}{med['loo_s']:>7.2f}"
              f"{med['import_s']:>9.2f}{med['process_s']:>10.2f}{min(r['process_s'] for r in runs):>9.2f}"
              f"{runs[-1]['method']:>10}{med['loo_px']:>8.3f}{med['error_mm']:>8.3f}{med['error_deg']:>8.4f}")
    print("wall_s, cpu_s: reading the set and solving (the solve's own figure, imports not counted; cpu_s with "
          "the processes it forks); detect_s: reading and detecting the images; loo_s: the leave-one-out folds "
          "(the closed forms' start beside the solves on all images: loo_s is what is left of them); the rest "
          "of wall_s is the solves on all images and the checks; import_s: importing numpy, OpenCV and the "
          "solve's modules; process_s: the whole fresh process of the timing script (interpreter start, "
          "imports, solve, exit); min_wall, min_proc: the fastest run's. Wall times, medians. cache: cold = an "
          "empty detection cache every run (every image detected), warm = every image's detection already "
          "cached by an earlier run")
    firsts = {key[0]: runs[0] for key, runs in res.items()}
    if "baseline" in firsts and "loo_all" in firsts["baseline"]:
        this, base = firsts["this"]["loo_all"], firsts["baseline"]["loo_all"]
        d = max(abs(this[k] - base[k]) for k in base if k in this)
        print(f"largest difference of any method's loo_px, this vs baseline: {d:.2e} px")


def bound_ratio(errors: np.ndarray, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """((2,) sqrt of the mean over seeds of (error / bound)^2, (2,) its standard error) for (n, 2) errors
    and (n, 2) per-seed Cramer-Rao bounds (translation mm, rotation deg). Each seed is normalised by its
    own bound (its views differ), and the standard error of the mean is carried through the square root."""
    q = (errors / bounds) ** 2
    q = q[np.all(np.isfinite(q), axis=1)]
    mean = q.mean(axis=0)
    se_mean = q.std(axis=0, ddof=1) / np.sqrt(len(q)) if len(q) > 1 else np.full(2, np.nan)
    return np.sqrt(mean), se_mean / (2.0 * np.sqrt(mean))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="deftrack-bench-handeye", description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--samples", type=int, default=20)
    p.add_argument("--noise-sigma", type=float, default=30.0, help="image intensity noise (grey levels)")
    p.add_argument("--robot-noise-mm", type=float, default=0.05)
    p.add_argument("--robot-noise-deg", type=float, default=0.01)
    p.add_argument("--setup", choices=("eye_to_hand", "eye_in_hand", "both"), default="both")
    p.add_argument("--speed", action="store_true", help="time solve (with leave-one-out) instead")
    p.add_argument("--baseline-tree", default=None, help="--speed: also time the code of this checkout")
    p.add_argument("--repeats", type=int, default=5, help="--speed: runs per variant")
    args = p.parse_args(argv)
    if args.speed:
        trees = {"this": Path(__file__).resolve().parents[1]}
        if args.baseline_tree:
            trees["baseline"] = Path(args.baseline_tree).resolve()
        load_before = os.getloadavg()
        res = speed(trees, args.repeats, args.samples)
        print_speed(res, args.samples, load_before, os.getloadavg())
        print_command_speed(command_speed(trees, args.repeats, args.samples), args.samples)
        print(f"load average after {', '.join(f'{v:.2f}' for v in os.getloadavg())}")
        return 0
    setups = ("eye_to_hand", "eye_in_hand") if args.setup == "both" else (args.setup,)
    res = run(setups, args.seeds, args.samples, args.noise_sigma, args.robot_noise_mm, args.robot_noise_deg)
    print(f"hand-eye error vs truth, median over {args.seeds} seeds, {args.samples} samples each")
    for setup in setups:
        print(f"\n{setup}")
        print(f"{'method':<12}{'trans_mm':>10}{'rot_deg':>10}{'max_mm':>9}{'max_deg':>9}{'rms_mm':>9}{'rms_deg':>9}")
        med = {}
        for name, e in res[setup].items():
            if name == BOUND:
                continue
            med[name] = np.nanmedian(e, axis=0)
            rms = np.sqrt(np.nanmean(e ** 2, axis=0))
            print(f"{name:<12}{med[name][0]:>10.3f}{med[name][1]:>10.4f}{np.nanmax(e[:, 0]):>9.3f}"
                  f"{np.nanmax(e[:, 1]):>9.4f}{rms[0]:>9.3f}{rms[1]:>9.4f}")
        # The bound is an RMS error length; a 3-D Gaussian error's median length is about 0.89 of it.
        bound_rms = np.sqrt(np.mean(res[setup][BOUND] ** 2, axis=0))
        print(f"{BOUND:<12}{'':>10}{'':>10}{'':>9}{'':>9}{bound_rms[0]:>9.3f}{bound_rms[1]:>9.4f}")
        closed = {k: v for k, v in med.items() if k != "refined"}
        best_t = min(closed, key=lambda k: closed[k][0])
        best_r = min(closed, key=lambda k: closed[k][1])
        print(f"refined vs best closed form: translation {closed[best_t][0] / med['refined'][0]:.1f}x "
              f"better than {best_t}, rotation {closed[best_r][1] / med['refined'][1]:.1f}x better than {best_r}")
        ratio, se = bound_ratio(res[setup]["refined"], res[setup][BOUND])
        print(f"refined RMS error / Cramer-Rao bound over {len(res[setup][BOUND])} seeds: translation "
              f"{ratio[0]:.2f} +- {se[0]:.2f}, rotation {ratio[1]:.2f} +- {se[1]:.2f}")
        print("  (an unbiased estimator's expected ratio is at least 1; 1 means it is efficient. Each seed's"
              " squared error\n   scatters by about its own size, so a few seeds' ratio scatters by the"
              " +- shown, about 0.6 / sqrt(seeds):\n   below 1 by less than that is chance, not an estimator"
              " beating the bound)")
    print(f"\nsolve time (all methods, no leave-one-out): median {np.median(res['solve_s']):.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
