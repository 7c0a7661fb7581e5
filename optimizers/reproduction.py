"""Reproduce the paper's optimization: staged GA on straight then circular walking, over seeds.

    nao-cpg reproduce --quick --out results/reproduce_quick     # a few minutes, reduced budget
    nao-cpg reproduce --seeds 0 1 2 3 4 --out results/reproduce  # the paper's budget

For every seed: the straight gait (99 genes, five stages), then the circular gait (inhibition
frozen at that seed's straight result, 48 genes in five stages); as comparisons, the joint
(unstaged) GA with the same number of evaluations and the other reading of the mutation rate
(``per-bit``). Prints and writes (``DIR/reproduction.md``, ``DIR/reproduction.json``) the
side-by-side table: stage, the paper's error, ours (mean +- sd over seeds), the reference's
harmonic error floor; and the best genomes walked in MuJoCo for 10 cycles beside the paper's
0.04 m per 3 s cycle and 0.349 rad per step. Per-run outputs lie in DIR/<variant>/seed_<S>/,
the best runs' figures are copied to DIR/<gait>_fit.png, DIR/<gait>_convergence.png and
DIR/<gait>_limit_cycle.png (the fitted CPG left running for 60 s: the fit window holds under two
cycles, so the table also gives each CPG's own period and its error over the last 5 s).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
from nao_cpg_env.paper import GAITS

QUICK = {"population": 100, "generations": 100, "seeds": [0, 1, 2]}


def harmonic_floor(ref, window, ks=(1, 2, 3)) -> dict[int, list[float]]:
    """Per CPG joint, the relative error of the reference's mean + first K harmonics (the best a
    K-harmonic output can do) over the fit window."""
    from nao_cpg_env.metrics import relative_error
    from nao_cpg_env.reference.harmonics import harmonic_reproduction
    from optimizers.fitness import PeriodicReference

    out = {}
    target = window.target(0.0)
    for k in ks:
        smooth = PeriodicReference(ref.period, ref.phase_time, harmonic_reproduction(ref.cycle, k))
        out[k] = relative_error(smooth.at(window.times), target).tolist()
    return out


COMPARISONS: tuple[str, ...] = ("joint", "joint-per-chromosome", "per-chromosome", "per-gene", "per-bit", "gray", "fixed-phase")


def comparison_config(name: str, seed: int, settings):
    """The straight-gait run of comparison variant ``name`` (None where it equals the default run).

    ``joint``: one GA over all genes with the staged run's total evaluations; ``joint-per-chromosome``:
    the same with the per-chromosome mutation reading; ``per-chromosome`` / ``per-gene`` / ``per-bit``:
    the staged GA with that reading of the mutation rate; ``gray``: Gray-coded genes; ``fixed-phase``: no time
    shift of the reference."""
    from dataclasses import replace

    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig

    if name in ("joint", "joint-per-chromosome"):
        mode = "per-chromosome" if name == "joint-per-chromosome" else settings.mutation_mode
        joint = GASettings.with_evaluations(5 * settings.evaluations, population=settings.population, mutation_mode=mode)
        return RunConfig(gait="straight", seed=seed, plan="joint", settings=joint)
    if name in ("per-chromosome", "per-gene", "per-bit"):
        if name == settings.mutation_mode:
            return None
        return RunConfig(gait="straight", seed=seed, settings=replace(settings, mutation_mode=name))
    if name == "gray":
        return None if settings.coding == "gray" else RunConfig(gait="straight", seed=seed, settings=replace(settings, coding="gray"))
    if name == "fixed-phase":
        return RunConfig(gait="straight", seed=seed, phase="fixed", settings=settings)
    raise ValueError(f"unknown comparison {name!r}; choose from {COMPARISONS}")


def draw_figures(result: dict, net, folder: Path) -> None:
    """fit.png and convergence.png of a finished run from its result.json."""
    from optimizers.results import plot_fit, plot_stage_histories, result_window

    window = result_window(net, result)
    title = f"{result['gait']} gait, {result['plan']} GA, seed {result['seed']}"
    plot_fit(folder / "fit.png", net, window, np.array(result["genome"]), result["reference"]["shift"],
             title + " (reference dashed, CPG solid)")
    plot_stage_histories(folder / "convergence.png", [(f"stage {r['stage']}", r["history"]) for r in result["stages"]], title)
    draw_limit_cycle(result, net, folder)


def draw_limit_cycle(result: dict, net, folder: Path) -> None:
    """limit_cycle.png of a finished run from its result.json (the fitted CPG left running)."""
    from optimizers.results import plot_limit_cycle, result_window

    window = result_window(net, result)
    title = f"{result['gait']} gait, {result['plan']} GA, seed {result['seed']}, left running (fit window shaded)"
    plot_limit_cycle(folder / "limit_cycle.png", net, window, np.array(result["genome"]), result["reference"]["shift"], title)


def mean_sd(values) -> tuple[float, float]:
    v = np.asarray(values, dtype=float)
    return float(np.mean(v)), float(np.std(v, ddof=1)) if v.size > 1 else 0.0


def stage_errors(result: dict, net) -> list[float]:
    """Mean relative error of each stage's joints, from the whole-network simulation of the final genome."""
    per = result["relative_error_full_network"]
    return [float(np.mean([per[net.joint_names[j]] for j in net.stage_joints(k)])) for k in range(1, 6)]


def fit_records(runs: dict, net) -> dict:
    """Per seed, both objectives of the final genome (``result.json``'s ``fit``, recomputed for runs
    made before it was recorded): window error, orbit error, period, settled (docs/fit.md)."""
    from nao_cpg_env.fit import fit_record, load_periodic_reference

    out = {}
    for seed, r in runs.items():
        rec = r.get("fit")
        if rec is None:
            ref = load_periodic_reference(r["reference"]["source"], period=r["settings"]["period"])
            rec = fit_record(net, np.array(r["genome"]), ref, r["settings"]["dt"], r["settings"].get("substeps", "auto"))
        out[seed] = {k: rec.get(k) for k in ("window_error", "orbit_error", "orbit_shape_error", "period", "settled")}
    return out


def limit_cycles(runs: dict, net) -> dict:
    """Per seed, the fitted CPG left running (``result.json``'s ``limit_cycle``, recomputed for
    runs written before it was recorded): its period and its mean error late in the run."""
    from optimizers.results import limit_cycle, result_window

    per_seed = {}
    for seed, r in runs.items():
        lc = r.get("limit_cycle")
        if lc is None:
            lc = limit_cycle(net, result_window(net, r), np.array(r["genome"]), r["reference"]["shift"])
        per_seed[seed] = {k: lc[k] for k in ("period", "relative_error_late_mean", "relative_error_late_best_shift_mean",
                                             "late_window", "reference_period")}
    return per_seed


def same_settings(old: dict | None, new: dict) -> bool:
    """Whether a finished run's settings are ``new``'s; a GA setting the old run's file lacks (added
    since, e.g. ``coding``) counts as equal when ``new`` holds its default."""
    from dataclasses import fields

    from optimizers.ga import GASettings

    if not isinstance(old, dict):
        return False
    defaults = {f.name: f.default for f in fields(GASettings)}
    old_ga = dict(old.get("settings") or {})
    for key, value in (new.get("settings") or {}).items():
        if key not in old_ga and key in defaults and defaults[key] == value:
            old_ga[key] = value
    return {**old, "settings": old_ga} == new


def reproduce(out_dir: Path, *, quick: bool = False, seeds: list[int] | None = None, population: int | None = None,
              generations: int | None = None, compare: tuple[str, ...] = ("joint", "per-bit"),
              existing_comparisons: bool = False, walk: bool = True, ship: bool = False, backend: str = "serial",
              workers: int | None = None, progress: bool = False, reuse: bool = False, command: str = "",
              overwrite: bool = False) -> dict:
    """Run (or reuse) every seed's straight, circular and comparison runs under ``out_dir`` and write
    ``reproduction.md`` / ``reproduction.json`` there; returns the summary. ``command`` is recorded
    in every result.json and the summary. A run folder that already holds a run is refused
    unless ``reuse`` (keep finished runs, continue interrupted ones) or ``overwrite``."""
    from nao_cpg_env.genomes import ship_genome
    from optimizers.checkpoint import CHECKPOINT_NAME
    from nao_cpg_env import paper
    from nao_cpg_env.networks import paper_network
    from optimizers.fitness import FitWindow, load_periodic_reference
    from optimizers.ga import GASettings
    from optimizers.protocol import RunConfig, array_digest, run_protocol, walk_genome
    from nao_cpg_env.genomes import genome_record
    from optimizers.results import write_json

    for name in compare:
        if name not in COMPARISONS:
            raise ValueError(f"unknown comparison {name!r}; choose from {COMPARISONS}")
    population = population or (QUICK["population"] if quick else paper.GA_POPULATION)
    generations = generations if generations is not None else (QUICK["generations"] if quick else paper.GA_GENERATIONS)
    seeds = list(seeds or (QUICK["seeds"] if quick else [0, 1, 2, 3, 4]))
    budget_note = (f"REDUCED BUDGET (--quick): population {population}, {generations} generations, seeds {seeds}; "
                   f"the paper's is population {paper.GA_POPULATION}, {paper.GA_GENERATIONS} generations"
                   if (population, generations) != (paper.GA_POPULATION, paper.GA_GENERATIONS)
                   else f"the paper's budget: population {population}, {generations} generations, seeds {seeds}")
    print(budget_note, flush=True)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    settings = GASettings(population=population, generations=generations)
    run_kw = dict(backend=backend, workers=workers, progress=progress)

    def run_one(cfg, folder, figures=True):
        done = folder / "result.json"
        if reuse and done.is_file():
            old = json.loads(done.read_text())
            ref = load_periodic_reference(cfg.reference or cfg.gait)
            if same_settings(old.get("settings"), json.loads(json.dumps(cfg.to_dict()))) and \
                    old.get("reference", {}).get("cycle_sha1") == array_digest(ref.cycle):
                print(f"reusing {done}", flush=True)
                return old
        # with reuse, a run stopped midway continues from its checkpoint; overwrite replaces old runs
        resume = reuse and (folder / CHECKPOINT_NAME).is_file()
        return run_protocol(cfg, folder, figures=figures, command=command, resume=resume, overwrite=overwrite or reuse,
                            **run_kw)

    variants: dict[str, dict[int, dict]] = {"straight": {}, "circular": {}}
    for seed in seeds:
        d = out_dir / "straight" / f"seed_{seed}"
        variants["straight"][seed] = run_one(RunConfig(gait="straight", seed=seed, settings=settings), d)
        dc = out_dir / "circular" / f"seed_{seed}"
        variants["circular"][seed] = run_one(
            RunConfig(gait="circular", seed=seed, settings=settings, straight_genome=str(d / "result.json")), dc)
        print(f"seed {seed}: straight {100 * variants['straight'][seed]['relative_error_mean']:.2f} %, "
              f"circular {100 * variants['circular'][seed]['relative_error_mean']:.2f} % "
              f"({time.perf_counter() - t_start:.0f} s so far)", flush=True)
        for name in compare:
            cfg = comparison_config(name, seed, settings)
            if cfg is None:  # the variant is the default setting itself
                continue
            if existing_comparisons and not (out_dir / name / f"seed_{seed}" / "result.json").is_file():
                continue
            variants.setdefault(name, {})[seed] = run_one(cfg, out_dir / name / f"seed_{seed}", figures=False)
            print(f"seed {seed}: {name} {100 * variants[name][seed]['relative_error_mean']:.2f} %", flush=True)

    nets = {g: paper_network(g) for g in GAITS}
    floors = {}
    for gait in GAITS:
        ref = load_periodic_reference(gait)
        floors[gait] = harmonic_floor(ref, FitWindow.build(nets[gait], ref))

    summary: dict = {"command": command, "budget": budget_note, "seeds": seeds, "population": population,
                     "generations": generations, "evaluations_per_run": 5 * settings.evaluations, "variants": {}}
    for name, runs in variants.items():
        gait = "circular" if name == "circular" else "straight"
        errs = np.array([stage_errors(r, nets[gait]) for r in runs.values()])  # (seeds, 5)
        summary["variants"][name] = {
            "gait": gait, "per_seed_stage_errors": {s: e.tolist() for s, e in zip(runs, errs)},
            "stage_mean": errs.mean(axis=0).tolist(), "stage_sd": (errs.std(axis=0, ddof=1) if len(runs) > 1 else 0 * errs[0]).tolist(),
            "stage_min": errs.min(axis=0).tolist(),
            "overall_mean_sd": mean_sd([r["relative_error_mean"] for r in runs.values()]),
            "seconds_mean": float(np.mean([r["seconds"] for r in runs.values()])),
            "stages_at_or_below_paper_all_seeds": [bool(np.all(errs[:, k] <= paper.STAGE_ERRORS[k])) for k in range(5)],
            "limit_cycle": limit_cycles(runs, nets[gait]),
            "fit": fit_records(runs, nets[gait]),
        }
    for gait in GAITS:
        floors_stage = {k: [float(np.mean([v[j] for j in nets[gait].stage_joints(s)])) for s in range(1, 6)] for k, v in floors[gait].items()}
        summary[f"harmonic_floor_{gait}"] = floors_stage

    # best genomes: walks, figures, shipping
    summary["best"] = {}
    for gait in GAITS:
        runs = variants[gait]
        best_seed = min(runs, key=lambda s: runs[s]["relative_error_mean"])
        best_dir = out_dir / gait / f"seed_{best_seed}"
        if not (best_dir / "fit.png").is_file():  # a run made without figures (e.g. first run as a comparison)
            draw_figures(runs[best_seed], nets[gait], best_dir)
        for seed, r in runs.items():  # runs made before limit_cycle.png was drawn
            if not (out_dir / gait / f"seed_{seed}" / "limit_cycle.png").is_file():
                draw_limit_cycle(r, nets[gait], out_dir / gait / f"seed_{seed}")
        for fig in ("fit.png", "convergence.png", "limit_cycle.png"):
            if (best_dir / fig).is_file():
                shutil.copy(best_dir / fig, out_dir / f"{gait}_{fig}")
        entry = {"seed": best_seed, "relative_error_mean": runs[best_seed]["relative_error_mean"], "dir": str(best_dir)}
        if walk:
            try:
                entry["walk"] = walk_genome(gait, runs[best_seed]["genome"], best_dir, cycles=10)
            except ValueError as exc:
                entry["walk"] = {"error": str(exc)}
        summary["best"][gait] = entry
        if ship:
            record = genome_record(nets[gait], np.array(runs[best_seed]["genome"]), gait=gait, seed=best_seed,
                                   command=command + f"  (best of seeds {seeds}: seed {best_seed})",
                                   relative_error_mean=runs[best_seed]["relative_error_mean"],
                                   stage_errors=stage_errors(runs[best_seed], nets[gait]),
                                   walk={k: entry.get("walk", {}).get(k) for k in ("fell", "forward_per_cycle", "yaw_per_step")})
            print(f"shipped {ship_genome(gait, record)}")
    summary["seconds"] = time.perf_counter() - t_start

    md = render(summary, paper)
    (out_dir / "reproduction.md").write_text(md + "\n")
    write_json(out_dir / "reproduction.json", summary)
    print(md)
    print(f"wrote {out_dir / 'reproduction.md'} and reproduction.json ({summary['seconds']:.0f} s)")
    return summary


def render(summary: dict, paper) -> str:
    """The reproduction's Markdown: stage table beside the paper, left-running summary, walks."""
    v = summary["variants"]

    def cell(name, k):
        if name not in v:
            return "-"
        m, s, lo = v[name]["stage_mean"][k], v[name]["stage_sd"][k], v[name]["stage_min"][k]
        n = len(v[name]["per_seed_stage_errors"])
        seeds = "" if n == len(summary["seeds"]) else f" [{n} seeds]"
        return f"{100 * m:.1f} ± {100 * s:.1f} (best {100 * lo:.1f}){seeds}"

    fs = summary["harmonic_floor_straight"]
    fc = summary["harmonic_floor_circular"]
    labels = {"per-chromosome": "mutation per-chromosome", "per-gene": "mutation per-gene", "per-bit": "mutation per-bit",
              "joint": "joint GA, same evaluations", "joint-per-chromosome": "joint GA per-chromosome, same evaluations",
              "gray": "Gray-coded genes", "fixed-phase": "phase fixed"}
    extra = [n for n in labels if n in v]
    lines = [f"Budget: {summary['budget']}. Relative error per stage (mean ± sd over seeds {summary['seeds']}, %), "
             "measured on the whole network's outputs of the final genome over the fit window 10-15 s.", "",
             "| stage | joints | paper | straight, staged GA | harmonic floor K=1 / K=3 | "
             + "".join(f"{labels[n]} | " for n in extra) + "circular, staged GA | circular floor K=1 / K=3 |",
             "|---|---|---|---|---|" + "---|" * len(extra) + "---|---|"]
    for k in range(5):
        lines.append(f"| {k + 1} | {paper.STAGE_NAMES[k]} | {100 * paper.STAGE_ERRORS[k]:.1f} | {cell('straight', k)} | "
                     f"{100 * fs[1][k]:.1f} / {100 * fs[3][k]:.1f} | " + "".join(f"{cell(n, k)} | " for n in extra)
                     + f"{cell('circular', k)} | {100 * fc[1][k]:.1f} / {100 * fc[3][k]:.1f} |")
    overall = " | ".join(f"{name}: {100 * d['overall_mean_sd'][0]:.1f} ± {100 * d['overall_mean_sd'][1]:.1f} %" for name, d in v.items())
    lines += ["", f"Mean over the 8 joints: {overall}.", ""]
    for name in GAITS:
        lc = v.get(name, {}).get("limit_cycle")
        if not lc:
            continue
        periods = [e["period"] for e in lc.values() if e["period"] is not None]
        late = 100 * np.array([e["relative_error_late_mean"] for e in lc.values() if e["relative_error_late_mean"] is not None])
        own = 100 * np.array([e["relative_error_late_best_shift_mean"] for e in lc.values()
                              if e["relative_error_late_best_shift_mean"] is not None])
        first = next(iter(lc.values()))
        span = f"{min(periods):.3f}-{max(periods):.3f} s" if periods else "none periodic"
        lines.append(f"Left running ({name}; the fit window holds under two cycles): CPG period {span} "
                     f"(reference {first['reference_period']:.3f} s; {len(periods)}/{len(lc)} periodic), mean error over "
                     f"{first['late_window'][0]:.0f}-{first['late_window'][1]:.0f} s "
                     + (f"{late.mean():.1f} ± {late.std(ddof=1) if late.size > 1 else 0.0:.1f} %, at each one's own best "
                        f"shift {own.mean():.1f} ± {own.std(ddof=1) if own.size > 1 else 0.0:.1f} %." if late.size else "- (diverged)."))
    lines += ["", "Both objectives of the final genomes (docs/fit.md; each at its own best shift; mean over seeds):", "",
              "| variant | window error (10-15 s) | orbit error | orbit shape error | period (s) | settled |",
              "|---|---|---|---|---|---|"]
    for name, d in v.items():
        recs = list(d.get("fit", {}).values())
        if not recs:
            continue

        def mean(key):
            vals = [r[key] for r in recs if r.get(key) is not None]
            return f"{100 * np.mean(vals):.1f} %" if vals else "-"

        periods = [r["period"] for r in recs if r.get("period") is not None]
        span = f"{min(periods):.3f}-{max(periods):.3f}" if periods else "no rhythm"
        lines.append(f"| {name} | {mean('window_error')} | {mean('orbit_error')} | {mean('orbit_shape_error')} | {span} | "
                     f"{sum(bool(r.get('settled')) for r in recs)}/{len(recs)} |")
    lines.append("")
    lines += ["| best genome | seed | mean error | fell in 10 cycles | forward per cycle (paper 0.04 m) | yaw per step (paper 0.349 rad circular) |",
              "|---|---|---|---|---|---|"]
    for gait, b in summary["best"].items():
        w = b.get("walk", {})
        if "fell" in w:
            lines.append(f"| {gait} | {b['seed']} | {100 * b['relative_error_mean']:.1f} % | {w['fell']} | "
                         f"{w['forward_per_cycle']:.3f} m | {w['yaw_per_step']:.3f} rad |")
        else:
            lines.append(f"| {gait} | {b['seed']} | {100 * b['relative_error_mean']:.1f} % | {w.get('error', 'not walked')} | | |")
    return "\n".join(lines)


