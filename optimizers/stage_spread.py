"""How much of a stage's spread over seeds is that stage's own search? Rerun stages of a
finished straight run, each alone with everything before it fixed, over many seeds and variants.

    nao-cpg stage-spread --result results/reproduce/straight/seed_0/result.json --stage 4 \
        --seeds 0 1 2 3 4 5 --variant binary --variant gray --variant pressure=1.5 --variant generations=100 \
        --json results/stage_spread_s4.json

A variant is a registered optimizer's settings (:mod:`optimizers.registry`), parts joined with
``,``: a part naming an optimizer picks it (default the GA), ``binary`` / ``gray`` (the gene
code), ``per-gene`` / ``per-chromosome`` / ``per-bit`` (the mutation reading) or ``KEY=VALUE``
over its settings fields (``pressure`` means ``selective_pressure``); ``cmaes`` / ``cmaes-ipop``
are pycma's defaults without / with IPOP restarts. A budget a variant does not set is the
default GA's evaluations per stage. Each stage starts from
the run's genome and reference shift (stage 1 searches its shift afresh), with the run's objective,
integration and period fit (a cycle run's stages score its settled orbit). Prints per stage and
variant the error of every seed and how many are at or below the paper's figure, and writes
them as JSON with the best after steps 0, 50, 100, 200, ... (generations of the GA).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np



#: Variant parts that stand for one setting (the GA's codings and mutation readings).
SHORTHANDS: dict[str, tuple[str, str]] = {
    "binary": ("coding", "binary"), "gray": ("coding", "gray"), "per-gene": ("mutation_mode", "per-gene"),
    "per-chromosome": ("mutation_mode", "per-chromosome"), "per-bit": ("mutation_mode", "per-bit"),
}
#: Short setting names of a ``KEY=VALUE`` part.
KEY_ALIASES: dict[str, str] = {"pressure": "selective_pressure"}
#: Whole variants that stand for others.
VARIANT_ALIASES: dict[str, str] = {"cmaes-ipop": "cmaes,restarts=ipop", "cmaes": "cmaes,restarts=none"}
#: The optimizer of a variant that names none.
DEFAULT_OPTIMIZER: str = "ga"


def variant_spec(text: str) -> tuple[str, dict[str, str]]:
    """``"gray,pressure=1.5"`` -> (``"ga"``, ``{"coding": "gray", "selective_pressure": "1.5"}``): a part
    naming a registered optimizer picks it (default :data:`DEFAULT_OPTIMIZER`), the others are
    :data:`SHORTHANDS` or ``KEY=VALUE`` settings of that optimizer."""
    from optimizers import registry

    name, raw = DEFAULT_OPTIMIZER, {}
    for part in filter(None, (p.strip() for p in VARIANT_ALIASES.get(text, text).split(","))):
        if part in registry.names():
            name = part
        elif part in SHORTHANDS:
            key, value = SHORTHANDS[part]
            raw[key] = value
        elif "=" in part:
            key, value = part.split("=", 1)
            raw[KEY_ALIASES.get(key.strip(), key.strip())] = value.strip()
        else:
            raise ValueError(f"variant {text!r}: {part!r} is not an optimizer ({', '.join(registry.names())}), "
                             f"a shorthand ({', '.join(SHORTHANDS)}) or KEY=VALUE")
    return name, raw


def parse_variant(text: str) -> dict:
    """The settings keywords of variant ``text``, parsed into the optimizer's field types."""
    from optimizers import registry

    name, raw = variant_spec(text)
    try:
        return registry.parse_overrides(name, raw)
    except ValueError as exc:
        raise ValueError(f"variant {text!r}: {exc}") from None


def variant_settings(text: str):
    """(optimizer name, settings) of variant ``text``: a budget of evaluations per stage that the
    variant does not set is the default GA's."""
    import dataclasses

    from optimizers import registry
    from optimizers.ga import GASettings

    name, _ = variant_spec(text)
    keywords = parse_variant(text)
    if "evaluations" in {f.name for f in dataclasses.fields(registry.get(name).settings_type)}:
        keywords.setdefault("evaluations", GASettings().evaluations)
    try:
        return name, registry.settings_from(name, overrides=keywords)
    except ValueError as exc:
        raise ValueError(f"variant {text!r}: {exc}") from None


def stage_optimizer(text: str, pool):
    """(the optimizer of variant ``text``, its settings as a dict)."""
    from optimizers import registry

    name, settings = variant_settings(text)
    return registry.create(name, settings, pool, progress=False), settings.to_dict()


def finished_run(result: Path, stages: list[int]):
    """(run record, network, genome, the run's objective window) of the finished straight run at
    ``result``; clear errors for a missing file, another kind of run or a stage outside 1-5."""
    from nao_cpg_env.genomes import read_genome
    from nao_cpg_env.networks import paper_network
    from optimizers.fitness import window_for
    from optimizers.results import result_window

    result = Path(result)
    if not result.is_file():
        raise FileNotFoundError(f"--result: no file at {result}")
    run = json.loads(result.read_text())
    if run.get("gait") != "straight" or run.get("plan", "staged") != "staged":
        raise ValueError(f"{result} is not a staged straight run")
    for stage in stages:
        if stage not in range(1, 6):
            raise ValueError(f"stage {stage}: the stages are 1 to 5")
    net = paper_network("straight")
    genome = read_genome(result, net)
    window = result_window(net, run)  # the run's own
    objective, settings = run.get("objective", "window"), run["settings"]
    if objective != "window":  # the run's objective scores its own window (the settled orbit's)
        window = window_for(objective, net, window.reference, settings["dt"], tuple(settings["window"]))
    return run, net, genome, window


def rerun(run: dict, net, window, genome, plan, optimizer, seed: int, checkpoint: Path | None = None,
          config: dict | None = None):
    """A :class:`~optimizers.staging.StagedRun` of ``plan`` alone from ``genome`` with the finished run's
    reference shift, objective, integration and period fit (stage 1 searches its shift afresh)."""
    from optimizers.staging import StagedRun

    settings = run["settings"]
    return StagedRun(net, window, genome, [plan], optimizer, seed, checkpoint, phase_search=plan.stage == 1,
                     shift=float(run["stages"][0]["shift"]), config=config or {},
                     fit_objective=run.get("objective", "window"), substeps=settings.get("substeps", "auto"),
                     period_fit=settings.get("period_fit", "term"),
                     integration_check=settings.get("integration_check", True),
                     neuron_peak=settings.get("neuron_peak"))


def stage_spread(result: Path, stages: list[int], seeds: list[int], variants: list[str] | None = None,
                 json_path: Path | None = None) -> dict:
    """Rerun ``stages`` of the finished straight run ``result`` alone, per seed and variant; the
    report (also written to ``json_path`` after every variant)."""
    from nao_cpg_env import paper
    from optimizers.backends import make_backend
    from optimizers.results import write_json
    from optimizers.staging import stage_plans

    variants = variants or ["binary"]
    for text in variants:
        variant_settings(text)  # fail before any stage runs
    run, net, genome, window = finished_run(result, stages)
    report = {"result": str(result), "seeds": list(seeds), "stages": {}}
    plans = stage_plans(net)
    with make_backend("serial") as pool:
        for stage in stages:
            plan = plans[stage - 1]
            target = paper.STAGE_ERRORS[stage - 1]
            entry = report["stages"][str(stage)] = {
                "paper": target, "original_error": float(run["stages"][stage - 1]["relative_error"]), "variants": {}}
            for text in variants:
                optimizer, settings = stage_optimizer(text, pool)
                errors, histories, t0 = [], [], time.perf_counter()
                for seed in seeds:
                    staged = rerun(run, net, window, genome, plan, optimizer, seed)
                    try:
                        _, res = staged.run()
                    except ValueError as exc:  # e.g. a variant whose best genome diverges: a failed run, not a lost sweep
                        print(f"stage {stage}, {text}, seed {seed}: {exc}", flush=True)
                        errors.append(float("inf"))
                        histories.append({})
                        continue
                    errors.append(float(res[0].relative_error))
                    h = res[0].history
                    # the best after steps 0, 50, 100, ... (generations of the GA)
                    histories.append({g: float(h[g]) for g in sorted({0, 50, 100, 200, 300, 400, len(h) - 1}) if g < len(h)})
                e = np.array(errors)
                hits = int(np.sum(e <= target))
                finite = lambda v: float(v) if np.isfinite(v) else None  # noqa: E731  (a failed run: null in JSON)
                entry["variants"][text] = {"settings": settings, "errors": [finite(v) for v in e], "history": histories,
                                           "mean": finite(e.mean()), "median": finite(np.median(e)), "min": finite(e.min()),
                                           "max": finite(e.max()), "at_or_below_paper": hits,
                                           "seconds": time.perf_counter() - t0}
                print(f"stage {stage}, {text:24s}: " + " ".join(f"{v:5.1f}" for v in 100 * e)
                      + f" %  mean {100 * e.mean():.1f}, best {100 * e.min():.1f}; <= paper {100 * target:.1f} %: "
                      f"{hits}/{e.size}  ({time.perf_counter() - t0:.0f} s)", flush=True)
                if json_path:  # after every variant: a long sweep keeps what it has measured
                    write_json(json_path, report)
    if json_path:
        print(f"wrote {json_path}")
    return report


#: The variant :func:`refine` runs unless told another: CMA-ES with IPOP restarts, each restart from a
#: random mean (a stage in a poor basin needs to leave it, which a search about its genes does not).
REFINE_VARIANT: str = "cmaes-ipop"


#: ``refine``'s stages argument for "the stages 2-5 above the paper's figure" (``--stage above-paper``).
ABOVE_PAPER: str = "above-paper"


def stages_above_paper(run: dict) -> list[int]:
    """Stages 2-5 of the finished run record ``run`` whose stage error is above the paper's figure."""
    from nao_cpg_env import paper

    return [k for k in range(2, len(paper.STAGE_ERRORS) + 1)
            if float(run["stages"][k - 1]["relative_error"]) > paper.STAGE_ERRORS[k - 1]]


def refine(result: Path, stages: list[int] | str, out_dir: Path, variant: str = REFINE_VARIANT, seed: int = 0,
           command: str | None = None) -> dict:
    """Rerun ``stages`` (2-5, or :data:`ABOVE_PAPER`: those above the paper's figure) of the finished
    straight run ``result`` alone with ``variant`` (seed ``seed``)
    and keep, per stage, the rerun's genes where their error is below the run's; writes
    ``out_dir/result.json`` (the run's record with those stages replaced, the whole-network and
    left-running figures measured again, ``refine`` saying what was kept) and returns it.

    Valid because stages 2-5 hang on the hip pitches alone (one-way coupling): a stage's genes move
    no other stage's outputs. Stage 1 is refused for that reason (every later stage would need
    rerunning). Each rerun checkpoints in ``out_dir/stage_K/`` and is resumed by the same call."""
    from optimizers import results as out
    from optimizers.backends import make_backend
    from optimizers.checkpoint import CHECKPOINT_NAME
    from optimizers.protocol import array_digest, network_figures
    from optimizers.rhythm import left_running
    from optimizers.staging import stage_plans

    above_paper = stages == ABOVE_PAPER
    if not above_paper:
        if 1 in stages:
            raise ValueError("stage 1 cannot be refined alone: stages 2-5 are fitted to its hip pitches (rerun the whole run)")
        if len(set(stages)) != len(stages):
            raise ValueError(f"--stage {stages}: a stage named twice")
    _, settings = variant_settings(variant)  # fails before anything runs
    run, net, genome, window = finished_run(result, [] if above_paper else stages)
    if above_paper:
        stages = stages_above_paper(run)
        print(f"stages above the paper's figure: {', '.join(map(str, stages)) or 'none'}", flush=True)
    out_dir = Path(out_dir)
    source = array_digest(genome)
    plans, refined = stage_plans(net), genome.copy()
    record = {"source": str(result), "source_genome_sha": source, "variant": variant, "settings": settings.to_dict(),
              "seed": int(seed), "stages": {}}
    stage_rows = [dict(s) for s in run["stages"]]
    with make_backend("serial") as pool:
        for stage in sorted(stages):
            plan = plans[stage - 1]
            optimizer, _ = stage_optimizer(variant, pool)
            checkpoint = out_dir / f"stage_{stage}" / CHECKPOINT_NAME
            checkpoint.parent.mkdir(parents=True, exist_ok=True)
            config = {"refine_of": source, "stage": stage, "variant": settings.to_dict(), "seed": int(seed)}
            new_genome, (res,) = rerun(run, net, window, genome, plan, optimizer, seed, checkpoint, config).run(
                resume=checkpoint.is_file())
            before = float(run["stages"][stage - 1]["relative_error"])
            kept = "rerun" if res.relative_error < before else "run"
            if kept == "rerun":
                refined[plan.genes] = new_genome[plan.genes]
                stage_rows[stage - 1] = res.to_dict()
            record["stages"][str(stage)] = {"run": before, "rerun": float(res.relative_error), "kept": kept,
                                            "evaluations": int(res.evaluations), "seconds": float(res.seconds)}
            print(f"stage {stage}: run {100 * before:.2f} %, rerun {100 * res.relative_error:.2f} % -> {kept}'s kept "
                  f"({res.evaluations} evaluations, {res.seconds:.0f} s)", flush=True)
    shift = float(run["reference"]["shift"])
    s = run["settings"]
    refined_run = {**run, "stages": stage_rows, "genome": [float(v) for v in refined],
                   **network_figures(net, window, refined, shift, window.reference, s["dt"], s.get("substeps", "auto"),
                                     tuple(s["window"])),
                   "evaluations": int(run["evaluations"]) + sum(r["evaluations"] for r in record["stages"].values()),
                   "refine": record, "command": command, "versions": out.package_versions()}
    refined_run["left_running"] = left_running(refined_run)
    out.write_json(out_dir / "result.json", refined_run)
    out.write_tables(out_dir, net, refined, f"straight gait, {run.get('optimizer')} seed {run.get('seed')}, "
                     f"stages {', '.join(map(str, sorted(stages)))} refined", fit=refined_run["fit"])
    print(f"wrote {out_dir / 'result.json'}", flush=True)
    return refined_run
