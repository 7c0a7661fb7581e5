"""Benchmark the batched CPG integration: P genomes x duration of the straight network.

Prints and writes JSON (default ``results/bench_cpg.json``):

- first-call compile time (fresh numba cache, separate process) and cached first call;
- batched ``simulate`` time with 1 and 2 numba threads (best and median of repeats);
- the two kernel layouts on the same arguments, 1 and 2 threads: row by row
  (``integrate_rows``) and population-major (``integrate_lanes``, what ``simulate`` uses for
  populations), checked bit-identical;
- the same maths as single-thread C loops (``scripts/bench/bench_cpg_ref.c``, given as ``c_source``): row by row (``cc -O2``) and
  population-major (``cc -O3 -march=native``), both ``-ffp-contract=off``, when a compiler exists;
- a plain per-individual Python/numpy Heun loop, timed on a subset and extrapolated to P;
- stage 2's ``stage_simulator`` (only the left knee + ankle integrated) vs full ``simulate``;
- every stage simulator's kernel with both layouts (``--stage-population`` offspring, the GA's
  0.9 x 200), i.e. the kernel's share of one GA generation.

Genomes: the paper's straight genome with a seeded 5 % multiplicative perturbation,
clipped to the gene bounds (so that every row runs the whole duration).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]  # the folder holding nao_cpg_env/ (source tree or site-packages)

_PROBE = """
import time, json
t0 = time.perf_counter()
from nao_cpg_env.networks import paper_network, paper_genome
net = paper_network("straight"); g = paper_genome("straight")
t1 = time.perf_counter()
net.simulate(g, 1.0)
t2 = time.perf_counter()
net.simulate([g, g], 1.0)
t3 = time.perf_counter()
net.simulate([g, g], 1.0)
t4 = time.perf_counter()
net.simulate([g] * 8, 1.0)
t5 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_serial_call_s": t2 - t1, "first_parallel_call_s": t3 - t2,
                  "warm_call_s": t4 - t3, "first_population_call_s": t5 - t4}))
"""


def probe_first_call(cache_dir: str | None) -> dict:
    """Time the first calls in a fresh interpreter (``cache_dir``: numba cache folder, None = default)."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    repo = str(REPO)
    env["PYTHONPATH"] = repo + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, check=True, cwd=repo)
    return json.loads(res.stdout.strip().splitlines()[-1])


def naive_simulate(net, genome: np.ndarray, n_steps: int, dt: float) -> np.ndarray:
    """Per-individual Heun loop with dense numpy (the baseline the compiled kernel replaces)."""
    p = net.decode(genome)
    tau1, tau2, beta = (np.repeat(a[0], 2) for a in (p.tau1, p.tau2, p.beta))
    r, W, c1, c2 = p.r[0], p.W[0], p.c1[0], p.c2[0]
    s = net.initial_state(1)
    x, v = s.x[0].copy(), s.v[0].copy()
    out = np.empty((n_steps, len(c1)))
    for t in range(n_steps):
        y = np.maximum(x, 0.0)
        k1x = (-x - beta * v - W @ y + r) / tau1
        k1v = (-v + y) / tau2
        xp, vp = x + dt * k1x, v + dt * k1v
        yp = np.maximum(xp, 0.0)
        k2x = (-xp - beta * vp - W @ yp + r) / tau1
        k2v = (-vp + yp) / tau2
        x, v = x + 0.5 * dt * (k1x + k2x), v + 0.5 * dt * (k1v + k2v)
        y = np.maximum(x, 0.0)
        out[t] = c1 * y[0::2] - c2 * y[1::2]
    return out


def c_baseline(net, genomes: np.ndarray, n_steps: int, dt: float, build_dir: str, source: Path | None = None) -> dict | None:
    """``{"rows": (run, outputs, label), "lanes": (...)}`` for ``bench_cpg_ref.c`` (same maths, one
    thread) built in ``build_dir``; ``run()`` fills ``outputs``. ``None`` if no C compiler works."""
    import ctypes

    from nao_cpg_env.cpg.network import DIVERGENCE_BOUND

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None
    if source is None or not Path(source).is_file():
        print("C baseline skipped: no bench_cpg_ref.c given", file=sys.stderr)
        return None
    params = net.decode(genomes)
    n_neurons, n_osc = len(net.neuron_names), len(net.oscillator_names)
    a = net._kernel_args(params, np.arange(n_neurons), np.arange(n_osc))
    x0 = net.initial_state(len(genomes))
    dbl = lambda arr: np.ascontiguousarray(arr, dtype=np.float64)  # noqa: E731
    lng = lambda arr: np.ascontiguousarray(arr, dtype=np.int64)  # noqa: E731
    buf = [dbl(x0.x), dbl(x0.v), dbl(a["inv_tau1"]), dbl(a["inv_tau2"]), dbl(a["beta"]), dbl(a["r"]), dbl(a["w"])]
    ind = [lng(a["indptr"]), lng(a["indices"])]
    gains = [dbl(a["c1"]), dbl(a["c2"])]
    ptr = lambda arr: arr.ctypes.data_as(ctypes.c_void_p)  # noqa: E731
    L, D = ctypes.c_long, ctypes.c_double
    runners = {}
    for layout, symbol, flags in (("rows", "cpg_heun", ["-O2"]), ("lanes", "cpg_heun_lanes", ["-O3", "-march=native"])):
        lib_path = Path(build_dir) / f"libcpgref_{layout}.so"
        built = subprocess.run([compiler, *flags, "-ffp-contract=off", "-shared", "-fPIC", "-o", str(lib_path),
                                str(source), "-lm"], capture_output=True, text=True)
        if built.returncode != 0:
            return None
        fn = getattr(ctypes.CDLL(str(lib_path)), symbol)
        out = np.full((len(genomes), n_steps, n_osc), np.nan)
        diverged = np.zeros(len(genomes), dtype=np.uint8)

        def call(fn=fn, out=out, diverged=diverged):
            fn(L(len(genomes)), L(n_neurons), L(n_osc), L(n_steps), D(dt), D(DIVERGENCE_BOUND),
               *map(ptr, buf), L(a["w"].shape[1]), *map(ptr, ind), *map(ptr, gains), ptr(out), ptr(diverged))

        runners[layout] = (call, out, f"{Path(compiler).name} {' '.join(flags)} -ffp-contract=off")
    return runners


def kernel_args(run) -> tuple[tuple, dict]:
    """Arguments of the (last) ``kernel.integrate`` call that ``run()`` makes."""
    from nao_cpg_env.cpg import kernel

    box = {}
    real = kernel.integrate

    def spy(*args, **kwargs):
        box["call"] = (args, kwargs)
        return real(*args, **kwargs)

    kernel.integrate = spy
    try:
        run()
    finally:
        kernel.integrate = real
    return box["call"]


def layouts(args: tuple, kwargs: dict, repeats: int, thread_counts: tuple[int, ...]) -> dict:
    """Both kernel layouts on the same arguments: ``{rows|lanes: {threads: stats}, bit_identical}``."""
    from nao_cpg_env.cpg import kernel

    fns = {"rows": kernel.integrate_rows, "lanes": kernel.integrate_lanes}
    ref = fns["rows"](*args, **{**kwargs, "parallel": False})
    same = all(np.array_equal(u, v, equal_nan=True) for u, v in zip(ref, fns["lanes"](*args, **kwargs)))
    contenders = {f"{name}_{n}": (n, lambda fn=fn, n=n: fn(*args, **{**kwargs, "parallel": n > 1}))
                  for name, fn in fns.items() for n in thread_counts}
    stats = interleaved(contenders, repeats)
    res: dict = {name: {str(n): stats[f"{name}_{n}"] for n in thread_counts} for name in fns}
    res["lanes_speedup_best"] = {str(n): res["rows"][str(n)]["best_s"] / res["lanes"][str(n)]["best_s"]
                                 for n in thread_counts}
    res["bit_identical"] = bool(same)
    return res


def interleaved(contenders: dict, repeats: int) -> dict:
    """Time ``{name: (numba threads, fn)}`` round-robin (one warm-up round), so that load from
    other processes hits every contender alike; ``{name: {best_s, median_s, repeats}}``."""
    import numba

    samples: dict[str, list[float]] = {k: [] for k in contenders}
    for rep in range(repeats + 1):
        for key, (n_threads, run) in contenders.items():
            numba.set_num_threads(n_threads)
            t0 = time.perf_counter()
            run()
            if rep:
                samples[key].append(time.perf_counter() - t0)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return {k: {"best_s": min(v), "median_s": statistics.median(v), "repeats": len(v)} for k, v in samples.items()}


def main(argv: list[str] | None = None, c_source: Path | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--population", type=int, default=200)
    ap.add_argument("--duration", type=float, default=20.0)
    from nao_cpg_env.cpg import DEFAULT_DT

    ap.add_argument("--dt", type=float, default=DEFAULT_DT)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--naive-subset", type=int, default=5, help="genomes timed with the naive loop (extrapolated)")
    ap.add_argument("--stage-population", type=int, default=180, help="offspring per stage-kernel call")
    ap.add_argument("--stage-duration", type=float, default=15.0, help="stage-kernel duration, s (the fit window)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("results"))
    args = ap.parse_args(argv)

    import numba

    from nao_cpg_env.networks import paper_genome, paper_network

    net = paper_network("straight")
    rng = np.random.default_rng(args.seed)
    base = paper_genome("straight")
    G = np.clip(base * (1 + 0.05 * rng.standard_normal((args.population, net.n_genes))), net.lower, net.upper)
    n_steps = len(net.times(args.duration, args.dt))

    with tempfile.TemporaryDirectory() as fresh:
        compile_probe = probe_first_call(fresh)
    probe_first_call(None)  # fills the default cache if the sources changed since it was written
    cached_probe = probe_first_call(None)

    net.simulate(G[:2], args.duration, args.dt)  # warm in this process
    out, diverged = net.simulate(G, args.duration, args.dt, return_status=True)
    result: dict = {
        "population": args.population, "duration_s": args.duration, "dt": args.dt, "steps": n_steps,
        "n_genes": net.n_genes, "diverged_rows": int(diverged.sum()),
        "first_call_fresh_cache": compile_probe, "first_call_cached": cached_probe,
        "cpu_count": os.cpu_count(), "numba_version": numba.__version__,
    }
    thread_counts = tuple(n for n in (1, 2) if n <= numba.config.NUMBA_NUM_THREADS)
    build_dir = tempfile.mkdtemp(prefix="cpgref")
    c_ref = c_baseline(net, G, n_steps, args.dt, build_dir, c_source)
    contenders = {}
    for n_threads in thread_counts:
        contenders[f"numba_{n_threads}"] = (n_threads, lambda: net.simulate(G, args.duration, args.dt, return_status=True))
    if c_ref is not None:
        contenders["c"] = (1, c_ref["rows"][0])
        contenders["c_lanes"] = (1, c_ref["lanes"][0])
    stats = interleaved(contenders, args.repeats)
    threads = {k.split("_")[1]: v for k, v in stats.items() if k.startswith("numba_")}
    result["simulate_threads"] = threads
    result["threading_layer"] = numba.threading_layer()
    call = kernel_args(lambda: net.simulate(G, args.duration, args.dt, return_status=True))
    result["kernel_layouts"] = layouts(*call, args.repeats, thread_counts)
    if c_ref is not None:
        c_stats = dict(stats["c"], compiler=c_ref["rows"][2])
        c_stats["max_abs_diff_vs_simulate"] = float(np.max(np.abs(c_ref["rows"][1] - out)))
        c_stats["numba_1_thread_over_c_best"] = threads["1"]["best_s"] / stats["c"]["best_s"]
        c_stats["numba_1_thread_over_c_median"] = threads["1"]["median_s"] / stats["c"]["median_s"]
        c_stats["numba_rows_1_thread_over_c_best"] = result["kernel_layouts"]["rows"]["1"]["best_s"] / stats["c"]["best_s"]
        c_lanes = dict(stats["c_lanes"], compiler=c_ref["lanes"][2])
        c_lanes["bit_identical_to_simulate"] = bool(np.array_equal(c_ref["lanes"][1], out, equal_nan=True))
        c_lanes["numba_lanes_1_thread_over_c_lanes_best"] = (result["kernel_layouts"]["lanes"]["1"]["best_s"]
                                                              / stats["c_lanes"]["best_s"])
        c_stats["bit_identical_to_simulate"] = bool(np.array_equal(c_ref["rows"][1], out, equal_nan=True))
        result["c_lanes_single_thread"] = c_lanes
        c_ref = c_stats
    shutil.rmtree(build_dir, ignore_errors=True)
    result["c_single_thread"] = c_ref

    subset = G[: args.naive_subset]
    t0 = time.perf_counter()
    naive = [naive_simulate(net, g, n_steps, args.dt) for g in subset]
    naive_s = time.perf_counter() - t0
    result["naive_loop"] = {
        "genomes_timed": len(subset), "seconds": naive_s, "per_genome_s": naive_s / len(subset),
        "extrapolated_population_s": naive_s / len(subset) * args.population,
        "max_abs_diff_vs_simulate": float(np.max(np.abs(np.array(naive) - out[: len(subset)]))),
    }

    stage = 2
    idx = list(net.stage_genes(stage))
    f = net.stage_simulator(stage, base, args.duration, args.dt)
    n_threads = numba.config.NUMBA_NUM_THREADS
    pair = interleaved({
        "full": (n_threads, lambda: net.simulate(G, args.duration, args.dt, return_status=True)),
        "stage": (n_threads, lambda: f(G[:, idx], return_status=True)),
    }, args.repeats)
    full, staged = pair["full"], pair["stage"]
    t0 = time.perf_counter()
    net.stage_simulator(stage, base, args.duration, args.dt)
    result["stage_simulator"] = {
        "stage": stage, "full_simulate": full, "stage_simulate": staged,
        "speedup_best": full["best_s"] / staged["best_s"], "setup_s": time.perf_counter() - t0,
        "threads": n_threads,
    }

    kernel_stages = {}
    for k in range(1, net.n_stages + 1):
        genes = list(net.stage_genes(k))
        Gk = np.clip(base * (1 + 0.05 * rng.standard_normal((args.stage_population, net.n_genes))), net.lower, net.upper)
        fk = net.stage_simulator(k, base, args.stage_duration, args.dt)
        call = kernel_args(lambda: fk(Gk[:, genes], return_status=True))
        kernel_stages[str(k)] = layouts(*call, args.repeats, thread_counts)
    result["stage_kernels"] = {"population": args.stage_population, "duration_s": args.stage_duration,
                               "stages": kernel_stages}

    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "bench_cpg.json"
    path.write_text(json.dumps(result, indent=2))
    P, T = args.population, n_steps
    print(f"straight network, P={P} genomes x {T} steps (dt={args.dt}), diverged rows: {result['diverged_rows']}")
    print(f"first call, fresh numba cache (compile): serial {compile_probe['first_serial_call_s']:.2f} s, "
          f"parallel {compile_probe['first_parallel_call_s']:.2f} s; with cache: "
          f"{cached_probe['first_serial_call_s']:.2f} s + {cached_probe['first_parallel_call_s']:.2f} s; first population-major "
          f"call {compile_probe['first_population_call_s']:.2f} s (compile), {cached_probe['first_population_call_s']:.2f} s (cached)")
    for n, t in threads.items():
        print(f"simulate, {n} thread(s): best {t['best_s']:.3f} s, median {t['median_s']:.3f} s")
    kl = result["kernel_layouts"]
    for n in map(str, thread_counts):
        print(f"kernel, {n} thread(s): rows best {kl['rows'][n]['best_s']:.3f} s, population-major best "
              f"{kl['lanes'][n]['best_s']:.3f} s ({kl['lanes_speedup_best'][n]:.1f}x)")
    print(f"kernel layouts bit-identical: {kl['bit_identical']}")
    if c_ref is not None:
        cl = result["c_lanes_single_thread"]
        print(f"C reference loop ({c_ref['compiler']}, 1 thread): best {c_ref['best_s']:.3f} s, median "
              f"{c_ref['median_s']:.3f} s; numba rows 1 thread / C = {c_ref['numba_rows_1_thread_over_c_best']:.2f} (best); "
              f"bit-identical {c_ref['bit_identical_to_simulate']}")
        print(f"C population-major loop ({cl['compiler']}, 1 thread): best {cl['best_s']:.3f} s; numba "
              f"population-major 1 thread / C = {cl['numba_lanes_1_thread_over_c_lanes_best']:.2f} (best); "
              f"bit-identical {cl['bit_identical_to_simulate']}")
    else:
        print("C reference loop: skipped (no working C compiler)")
    nv = result["naive_loop"]
    print(f"naive numpy loop: {nv['per_genome_s'] * 1e3:.1f} ms/genome (timed on {nv['genomes_timed']}), "
          f"extrapolated {nv['extrapolated_population_s']:.1f} s for P={P}; max |diff| {nv['max_abs_diff_vs_simulate']:.1e}")
    st = result["stage_simulator"]
    print(f"stage {stage} simulator: best {st['stage_simulate']['best_s']:.3f} s vs full {st['full_simulate']['best_s']:.3f} s "
          f"({st['speedup_best']:.1f}x, {st['threads']} threads), setup {st['setup_s']:.3f} s")
    ks = result["stage_kernels"]
    print(f"stage kernels, {ks['population']} offspring x {ks['duration_s']:g} s (best, ms):")
    for k, st_k in ks["stages"].items():
        cells = ", ".join(f"{n} thread(s) rows {1e3 * st_k['rows'][n]['best_s']:.2f} / population-major "
                          f"{1e3 * st_k['lanes'][n]['best_s']:.2f} ({st_k['lanes_speedup_best'][n]:.1f}x)"
                          for n in map(str, thread_counts))
        print(f"  stage {k}: {cells}; bit-identical {st_k['bit_identical']}")
    print(f"wrote {path}")
    return result


if __name__ == "__main__":
    main()
