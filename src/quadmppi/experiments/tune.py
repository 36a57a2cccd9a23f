"""`quadmppi tune`: a seeded Optuna search over MPPI's parameters, judged on held-out seeds.

The spec is a sweep spec (`spec.SweepSpec`) with one `[[config]]` (the configuration to start
from, the *base*) and a `[tune]` table (`spec.TuneSpec`): the parameters to search, the sampler
(TPE or CMA-ES, seeded), the number of trials and how many are flown at once.

- A trial is the base with the sampled parameters, flown on every (fault × trajectory or scene ×
  training seed) of the spec: the spec's `seeds` are the training seeds. Its value is the mean
  over those runs of `objective` (each run's mean or max position error), a run that diverged
  or collided counting as `PENALTY_M` (so that a short flight into a wall never looks good).
- The base is trial 0 (enqueued), so the search starts from it and the report compares with it.
- Trials are asked `batch` at a time and their runs flown together on the backend; the batch
  size, not the number of workers, fixes the sequence of trials, so a seeded search gives the
  same trials on one core and on a cluster.
- The `finalists` best trials and the base are then flown on `heldout_seeds`, which the search
  never saw; the best of them there is the result (the base when none beats it), written as an
  MPPIConfig TOML file that `--config FILE` loads.
"""
from __future__ import annotations

import math

from .spec import MPPI_CONTROLLERS, SweepSpec, configs, search_kinds
from .sweep import _stats, expand, run_sweep, warm_up

PENALTY_M = 25.0  # m: a diverged or colliding run's value (the divergence distance of `sim.fly`)


def _optuna():
    try:
        import optuna
    except ImportError:
        raise ValueError("quadmppi tune: needs Optuna (pip install 'quadmppi[tune]')") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _sampler(optuna, t):
    if t.sampler == "cmaes":
        try:
            import cmaes  # noqa: F401 - Optuna's CmaEsSampler needs it
        except ImportError:
            raise ValueError("sampler = 'cmaes': needs the cmaes package (pip install 'quadmppi[tune]')") from None
        return optuna.samplers.CmaEsSampler(seed=t.seed, warn_independent_sampling=False)  # starts mid-range
    return optuna.samplers.TPESampler(seed=t.seed, constant_liar=True, n_startup_trials=min(10, max(2, t.trials // 4)))


def _key(p) -> str:
    return f"{p.name}_scale" if search_kinds()[p.name] == "vector" else p.name


def base_values(t, base) -> dict:
    """The search parameters' values at the base configuration (vector factors 1); those outside
    their range are left out (the base then is not enqueued on them)."""
    out = {}
    for p in t.param:
        v = 1.0 if search_kinds()[p.name] == "vector" else getattr(base, p.name)
        if p.low <= v <= p.high:
            out[_key(p)] = int(v) if search_kinds()[p.name] == "int" else float(v)
    return out


def apply(base, t, values: dict):
    """The base MPPIConfig with the sampled `values` ({key: value}; a ValueError when invalid)."""
    changes = {}
    for p in t.param:
        v = values[_key(p)]
        kind = search_kinds()[p.name]
        changes[p.name] = tuple(x * v for x in getattr(base, p.name)) if kind == "vector" else v
    return base.replace(**changes)


def _suggest(trial, t) -> dict:
    out = {}
    for p in t.param:
        kind = search_kinds()[p.name]
        if kind == "int":
            out[_key(p)] = trial.suggest_int(_key(p), int(p.low), int(p.high), log=p.log)
        else:
            out[_key(p)] = trial.suggest_float(_key(p), p.low, p.high, log=p.log)
    return out


def value(rows: list[dict], objective: str) -> float:
    """The mean of `objective` over `rows`, a diverged or colliding run counting PENALTY_M."""
    vals = [PENALTY_M if (r["diverged"] or r["collisions"] or not math.isfinite(r[objective])) else r[objective]
            for r in rows]
    return sum(vals) / len(vals) if vals else math.nan


def tune(spec: SweepSpec, backend, folder=".", progress: bool = False) -> dict:
    """Run the search (module docstring) on `backend` (entered); returns a dict: trials
    [{number, values, value, state}], finalists [{name, number, values, train, heldout, heldout_std,
    heldout_worst}], best (its name), best_config (MPPIConfig), base_config, improvement (relative,
    held-out), rows (every run's row: training and held-out), importance ({key: share})."""
    optuna = _optuna()
    t = spec.tune
    if t is None:
        raise ValueError("the spec has no [tune] table")
    if len(spec.config) != 1:
        raise ValueError(f"config: tune starts from one configuration, the spec has {len(spec.config)} "
                         "([[config]] tables); keep one")
    if not all(c in MPPI_CONTROLLERS for c in spec.controllers):
        raise ValueError(f"controllers = {list(spec.controllers)!r}: tune searches MPPI's parameters; "
                         f"name only {', '.join(MPPI_CONTROLLERS)}")
    overlap = set(spec.seeds) & set(t.heldout_seeds)
    if overlap:
        raise ValueError(f"tune.heldout_seeds: {sorted(overlap)} are training seeds too (seeds); held out means unseen")
    (base_name, base), = configs(spec, folder).items()
    warm_up(expand(spec, folder))  # every file and name checked, every kernel cached, before the workers fly
    start = base_values(t, base)
    study = optuna.create_study(direction="minimize", sampler=_sampler(optuna, t))
    if len(start) == len(t.param):
        study.enqueue_trial(start)
    trials, rows_all, cfgs = [], [], {}
    bar = _bar(progress, t.trials, "trials")
    try:
        while len(trials) < t.trials:
            asked = [study.ask() for _ in range(min(t.batch, t.trials - len(trials)))]
            batch = {}
            for trial in asked:
                vals = _suggest(trial, t)
                try:
                    batch[f"trial{trial.number}"] = (trial, vals, apply(base, t, vals))
                except ValueError as exc:  # e.g. dt below the control period: not a configuration
                    study.tell(trial, state=optuna.trial.TrialState.FAIL)
                    trials.append({"number": trial.number, "values": vals, "value": math.nan, "state": "invalid",
                                   "why": str(exc).splitlines()[0]})
            runs = expand(spec, folder, mppi={k: c for k, (_, _, c) in batch.items()})
            rows = run_sweep(runs, backend)
            rows_all += rows
            for name, (trial, vals, cfg) in batch.items():
                v = value([r for r in rows if r["config"] == name], t.objective)
                study.tell(trial, v)
                cfgs[name] = cfg
                trials.append({"number": trial.number, "values": vals, "value": v, "state": "complete"})
            if bar is not None:
                bar.update(len(asked))
                done = [x for x in trials if x["state"] == "complete"]
                if done:
                    bar.set_postfix_str(f"best {min(x['value'] for x in done):.4f} m")
    finally:
        if bar is not None:
            bar.close()
    trials.sort(key=lambda x: x["number"])
    chosen = {}
    for x in sorted((x for x in trials if x["state"] == "complete"), key=lambda x: (x["value"], x["number"])):
        cfg = cfgs[f"trial{x['number']}"]
        if cfg != base and cfg not in chosen.values():  # the best distinct configurations but the base
            chosen[f"trial{x['number']}"] = cfg
        if len(chosen) == t.finalists:
            break
    train = {f"trial{x['number']}": x["value"] for x in trials}
    if cfgs.get("trial0") == base:
        train["base"] = train["trial0"]
    else:  # the base was not a trial (outside the search range): its training value for the report
        base_rows = run_sweep(expand(spec, folder, mppi={"base": base}), backend)
        rows_all += base_rows
        train["base"] = value(base_rows, t.objective)
    held = expand(spec, folder, seeds=t.heldout_seeds, mppi={"base": base, **chosen})
    held_rows = run_sweep(held, backend, progress=progress, desc="held-out")
    rows_all += held_rows
    finalists = []
    for name in ["base", *chosen]:
        rs = [r for r in held_rows if r["config"] == name]
        errs = [r[t.objective] for r in rs]
        number = None if name == "base" else int(name.removeprefix("trial"))
        finalists.append({"name": name, "number": number,
                          "values": start if name == "base" else next(x["values"] for x in trials if x["number"] == number),
                          "train": train[name],
                          "heldout": value(rs, t.objective), "heldout_std": _stats(errs)[1], "heldout_worst": max(errs),
                          "diverged": sum(r["diverged"] for r in rs), "collisions": sum(r["collisions"] for r in rs)})
    best = min(finalists, key=lambda f: (f["heldout"], f["name"] != "base"))
    base_held = finalists[0]["heldout"]
    importance, method = {}, ""
    complete = [x for x in trials if x["state"] == "complete"]
    if len(complete) >= 4 and len(t.param) > 1:
        evaluator, method = _importance_evaluator(optuna, t.seed)
        try:
            importance = dict(optuna.importance.get_param_importances(study, evaluator=evaluator))
        except (RuntimeError, ValueError):  # too few distinct trials
            importance = {}
    best_cfg = (base if best["name"] == "base" else chosen[best["name"]]).replace(seed=base.seed)
    return {"spec": spec, "base_name": base_name, "base_config": base, "trials": trials, "finalists": finalists,
            "best": best["name"], "best_config": best_cfg, "improvement": 1.0 - best["heldout"] / base_held
            if base_held > 0 else 0.0, "rows": rows_all, "importance": importance, "importance_method": method}


def _importance_evaluator(optuna, seed: int):
    """fANOVA (seeded) where scikit-learn is installed, else PED-ANOVA (Optuna's own, no extra
    package; deterministic): (evaluator, its name)."""
    try:
        import sklearn  # noqa: F401
    except ImportError:
        return optuna.importance.PedAnovaImportanceEvaluator(), "PED-ANOVA"
    return optuna.importance.FanovaImportanceEvaluator(seed=seed), "fANOVA"


def _bar(progress: bool, total: int, desc: str):
    if not progress:
        return None
    import sys

    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, unit="trial", desc=desc, disable=None)


def _fmt_values(values: dict) -> str:
    return ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in values.items())


def format_report(result: dict) -> str:
    """The search as text: the trials, the finalists on the held-out seeds, the verdict."""
    spec = result["spec"]
    t = spec.tune
    lines = [f"tune {spec.name}: {len(result['trials'])} trials ({t.sampler}, seed {t.seed}, batch {t.batch}), "
             f"objective: mean {t.objective} over {len(spec.faults)} fault(s) × "
             f"{len(spec.scenes) or len(spec.trajectories)} {'scene' if spec.scenes else 'trajector'}"
             f"{'s' if spec.scenes else 'ies'} × {len(spec.seeds)} training seed(s), {spec.loops:g} loops; "
             f"a diverged or colliding run counts {PENALTY_M:g} m",
             "", f"{'trial':>5s} {'train [m]':>10s}  parameters"]
    best_so_far = math.inf
    for x in result["trials"]:
        mark = ""
        if x["state"] == "complete" and x["value"] < best_so_far:
            best_so_far, mark = x["value"], " *"
        v = f"{x['value']:10.4f}" if x["state"] == "complete" else f"{'invalid':>10s}"
        lines.append(f"{x['number']:5d} {v}  {_fmt_values(x['values'])}{mark}")
    lines += ["", f"held-out seeds {list(t.heldout_seeds)}: the {len(result['finalists']) - 1} best distinct trials "
                  "and the base", f"{'candidate':10s} {'train':>8s} {'held-out mean ± std':>22s} {'worst':>8s}"
                                  f" {'div':>4s} {'coll':>5s}  parameters"]
    for f in result["finalists"]:
        lines.append(f"{f['name']:10s} {f['train']:8.4f} {f['heldout']:12.4f} ± {f['heldout_std']:7.4f} "
                     f"{f['heldout_worst']:8.4f} {f['diverged']:4d} {f['collisions']:5d}  {_fmt_values(f['values'])}")
    if result["importance"]:
        lines += ["", f"parameter importance ({result['importance_method']}): " + ", ".join(f"{k} {v:.2f}" for k, v in result["importance"].items())]
    base = result["finalists"][0]
    if result["best"] == "base":
        lines += ["", f"verdict: no trial beats the base configuration ({result['base_name']}) on the held-out seeds "
                      f"({base['heldout']:.4f} m); best.toml is the base. "
                      + _why_not(result)]
    else:
        best = next(f for f in result["finalists"] if f["name"] == result["best"])
        lines += ["", f"verdict: {best['name']} improves the held-out mean from {base['heldout']:.4f} m "
                      f"({result['base_name']}) to {best['heldout']:.4f} m ({100 * result['improvement']:.1f} % less); "
                      f"best.toml is it: {_fmt_values(best['values'])}"]
    return "\n".join(lines)


def _why_not(result: dict) -> str:
    fins = result["finalists"]
    if len(fins) == 1:
        return "No trial differed from the base."
    base = fins[0]
    gain_train = base["train"] - min(f["train"] for f in fins[1:])
    if gain_train <= 0:
        return "No trial beat it on the training seeds either: the base is at an optimum of this search space."
    return (f"The best trials beat it on the training seeds by {gain_train:.4f} m, which the held-out seeds do not "
            "confirm: the gain was seed noise (more training seeds or loops make the objective less noisy).")


def to_json(result: dict) -> dict:
    """The search as plain data (no configuration objects)."""
    return {"spec": result["spec"].to_toml(), "base": result["base_name"], "trials": result["trials"],
            "finalists": result["finalists"], "best": result["best"], "improvement": result["improvement"],
            "importance": result["importance"], "importance_method": result["importance_method"], "best_config": result["best_config"].to_toml()}


def history(result: dict) -> tuple[list[int], list[float]]:
    """(trial numbers, training values) of the complete trials, in order."""
    xs = [x for x in result["trials"] if x["state"] == "complete"]
    return [x["number"] for x in xs], [x["value"] for x in xs]

