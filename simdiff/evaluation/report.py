"""The evaluation report: :class:`~simdiff.evaluation.protocol.EvalResults` -> Markdown + PNG plots + JSON.

``write_report(results, out_dir)`` writes ``README.md`` (Table 1 and Table 2 analogues with the paper's rows quoted
beside ours, the environment response, inference time, and every target of the bundled-model issue judged with
its gap and cause), the plots it links, and ``results.json`` (everything measured, for diffing runs).
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from simdiff.evaluation import environment_response as er
from simdiff.evaluation import paper_reference as paper
from simdiff.evaluation.protocol import CATEGORICAL, EvalResults, Row
from simdiff.evaluation.text_motion import Estimate
from simdiff.model.config import MDM_GUIDANCE

REPORT_FILE = "README.md"
RESULTS_FILE = "results.json"
METHOD_NAMES = {"ground truth": "Ground truth", "backbone": "Backbone (alpha 0)", "physdiff": "PhysDiff",
                "simdiff": "SimDiff"}
TEXT_COLS = ("r_precision_top3", "mm_dist", "fid", "diversity")
PHYS_COLS = ("penetration", "floating", "sliding")
HEADER = ("| method | sampler | alpha | N x R | R-prec top-3 ↑ | MM-Dist ↓ | FID ↓ | Diversity → | "
          "penetration mm ↓ | floating mm → | sliding mm ↓ | tracked ↑ |")


# ------------------------------------------------------------------------------------------- formatting

def _num(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x:.{digits}f}"


def _ratio(x: float | None, digits: int) -> str:
    """A ratio as "1.4x", or "n/a" (never "n/ax") when there is none (a backbone-only model has no SimDiff time)."""
    number = _num(x, digits)
    return number if number == "n/a" else number + "x"


def _est(e: Estimate | dict | None, digits: int = 3) -> str:
    if e is None:
        return "n/a"
    mean, conf, n = (e.mean, e.conf, e.n) if isinstance(e, Estimate) else (e["mean"], e["conf"], e["n"])
    return f"{mean:.{digits}f} ± {conf:.{digits}f}" if n > 1 else f"{mean:.{digits}f}"


def _mean(e: Estimate | dict | None) -> float | None:
    if e is None:
        return None
    return e.mean if isinstance(e, Estimate) else e["mean"]


def _method_name(row: Row) -> str:
    return METHOD_NAMES[row.method] + ("" if row.variant is None else f" ({row.variant})")


def _row_md(row: Row) -> str:
    text = row.text or {}
    cells = [_method_name(row), row.sampler or "-", "-" if row.alpha is None else f"{row.alpha:g}",
             f"{row.samples} x {row.replications}"]
    cells += [_est(text.get(c)) for c in TEXT_COLS]
    cells += [_num(row.physics[c], 3) for c in PHYS_COLS]
    if row.tracked is None:
        cells.append("-")
    else:
        refused = f", {row.refused} refused" if row.refused else ""
        cells.append(f"{row.tracked:.0%} of {row.tracked_n}{refused}")
    return "| " + " | ".join(cells) + " |"


def _paper_md(values: Sequence[float], label: str) -> str:
    cells = [f"*{label}*", "", "", ""] + [f"*{v:g}*" for v in values] + [""]
    return "| " + " | ".join(cells) + " |"


def _find(rows: Sequence[Row], method: str, sampler: str | None, variant: str | None = None) -> Row | None:
    return next((r for r in rows if r.method == method and r.sampler == sampler and r.variant == variant), None)


# ------------------------------------------------------------------------------------------- plots

def _figure(width: float = 6.0, height: float = 3.6):
    from matplotlib.figure import Figure  # no pyplot: no global backend state, works headless

    fig = Figure(figsize=(width, height), dpi=100)
    return fig


def plot_gravity(response: dict[str, Any], path: Path) -> Path:
    fig = _figure(10, 3.8)
    ax_apex, ax_flight = fig.subplots(1, 2)
    for prompt, data in response["gravity"].items():
        g = np.abs(data["gravities"])
        apex, flight = np.asarray(data["apex"]), np.asarray(data["flight"])
        line, = ax_apex.plot(g, apex.mean(axis=1), "o-", lw=2, label=prompt)
        ax_apex.plot(g, apex, color=line.get_color(), alpha=0.25, lw=1)
        ax_flight.plot(g, flight.mean(axis=1), "o-", lw=2, color=line.get_color(), label=prompt)
    ax_apex.set(xlabel="|g| (m/s²)", ylabel="pelvis apex above floor (m)", title="apex vs gravity (thin: seeds)")
    ax_flight.set(xlabel="|g| (m/s²)", ylabel="longest flight (s)", title="flight time vs gravity (seed mean)")
    for ax in (ax_apex, ax_flight):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_wind(response: dict[str, Any], path: Path) -> Path:
    fig = _figure(10, 3.8)
    axes = fig.subplots(1, 2)
    for ax, axis in zip(axes, ("x", "y")):
        for prompt, data in response["wind"].items():
            winds, drift = np.asarray(data[axis]["winds"]), np.asarray(data[axis]["drift"])
            line, = ax.plot(winds, drift.mean(axis=1), "o-", lw=2, label=prompt)
            for k in range(drift.shape[1]):
                ax.scatter(winds, drift[:, k], color=line.get_color(), alpha=0.3, s=10)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set(xlabel=f"w_{axis} (N)", ylabel=f"drift along +{'X' if axis == 'x' else 'Z'} vs no wind (m)",
               title=f"wind along {'X' if axis == 'x' else 'Z (w_y)'}: same seed with and without")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_unseen(unseen: dict[str, Any], path: Path) -> Path:
    fig = _figure(10, 3.8)
    ax_top, ax_bar = fig.subplots(1, 2)
    for key, colour in (("earth", "tab:grey"), ("combo", "tab:blue")):
        for k, traj in enumerate(unseen["trajectories"][key]):
            t = np.asarray(traj)
            ax_top.plot(t[:, 0], t[:, 2], color=colour, alpha=0.8,
                        label=("Earth, no wind" if key == "earth" else "g -1.62, diagonal wind") if k == 0 else None)
    wx, wy = unseen["wind"]
    ax_top.annotate("", xy=(0.3 * wx / 10, 0.3 * wy / 10), xytext=(0, 0), arrowprops={"arrowstyle": "->"})
    ax_top.set(xlabel="X (m)", ylabel="Z (m)", title="pelvis path seen from above (arrow: wind)", aspect="equal")
    ax_top.legend(fontsize=7)
    ax_top.grid(True, alpha=0.3)
    seeds = np.arange(len(unseen["apex_gain"]))
    ax_bar.bar(seeds - 0.2, unseen["apex_gain"], 0.4, label="apex gain vs Earth, same wind (m)")
    ax_bar.bar(seeds + 0.2, unseen["drift_along_wind"], 0.4, label="drift along wind vs no wind (m)")
    ax_bar.axhline(0.0, color="k", lw=0.8)
    ax_bar.set(xlabel="seed", title="both effects per seed (> 0 expected)")
    ax_bar.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_sweep(rows: Sequence[Row], path: Path) -> Path:
    fig = _figure(10, 3.6)
    ax_text, ax_phys = fig.subplots(1, 2)
    alphas = [r.alpha for r in rows]
    fid = [_mean((r.text or {}).get("fid")) for r in rows]
    rprec = [_mean((r.text or {}).get("r_precision_top3")) for r in rows]
    ax_text.plot(alphas, fid, "o-", label="FID")
    ax_text.set(xlabel="alpha", ylabel="FID", xscale="symlog", title="text-motion vs adapter scale")
    twin = ax_text.twinx()
    twin.plot(alphas, rprec, "s--", color="tab:orange", label="R-prec top-3")
    twin.set_ylabel("R-precision top-3")
    for col, style in zip(PHYS_COLS, ("o-", "s-", "^-")):
        ax_phys.plot(alphas, [r.physics[col] for r in rows], style, label=col)
    ax_phys.set(xlabel="alpha", ylabel="mm", xscale="symlog", title="physics vs adapter scale")
    ax_phys.legend(fontsize=7)
    for ax in (ax_text, ax_phys):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    return path


def plot_timing(timing: dict[str, Any], path: Path) -> Path:
    fig = _figure(6, 3.6)
    ax = fig.subplots()
    samplers = list(timing["per_sample_s"])
    methods = ["backbone", "simdiff", "physdiff"]
    for i, m in enumerate(methods):
        vals = [timing["per_sample_s"][s].get(m, np.nan) for s in samplers]
        ax.bar(np.arange(len(samplers)) + (i - 1) * 0.27, vals, 0.27, label=m)
    ax.set_xticks(np.arange(len(samplers)), [f"{s}{' (extrapolated)' if s == 'ddpm1000' else ''}" for s in samplers])
    ax.set(ylabel="seconds per sample (batch 1)", yscale="log", title="inference time, side by side")
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3, axis="y")
    fig.tight_layout()
    fig.savefig(path)
    return path


# ------------------------------------------------------------------------------------------- targets

def _same_outputs(a: Row | None, b: Row | None) -> bool:
    """True when two rows' physics metrics agree to 1e-9: the adapters changed nothing."""
    return a is not None and b is not None and all(abs(a.physics[c] - b.physics[c]) < 1e-9 for c in PHYS_COLS)


def _model_cause(results: EvalResults) -> str:
    model = results.model
    if not model["has_adapters"]:
        return "the model has no adapters (a backbone-only checkpoint), so there is no SimDiff to measure"
    if model["meta"].get("adapters_trained") is False:
        return "the model's adapters are untrained (W_up = 0), so SimDiff is the backbone bit for bit"
    return ""


#: Floor artefacts (mm) below the tables' third decimal count as none: a ratio to a backbone that has none would be
#: noise over nothing (a 0.007 mm penetration read as "x7e9" once), so such a term is met only if SimDiff has none too.
FLOOR_RESOLUTION_MM = 1e-3


def _floor_term(col: str, sim: Row, base: Row, bound: float) -> tuple[str, bool]:
    """(the measured text, met) of one relative floor bound (penetration <= 1/3 or sliding <= 1/2 of the backbone)."""
    s, b = sim.physics[col], base.physics[col]
    if b < FLOOR_RESOLUTION_MM:
        return f"{col} {s:.3f} mm (the backbone's {b:.3f}: none to remove)", s < FLOOR_RESOLUTION_MM
    return f"{col} x{s / b:.2f}", s <= bound * b


def _quality_gap(sim: Row, base: Row, sweep: bool, truth: Row | None = None) -> str:
    """Which of the quality bounds SimDiff's row misses, each with its two values; where one sample's weight in
    R-precision (1 / (N x R)) exceeds the 0.03 bound, the row cannot resolve that bound, and the gap says so; so
    too where a missed FID is no higher than the ground-truth row's (``truth``: a second draw of real motions, the
    FID of no model error at that sample size) from as many samples or more (FID's bias grows as N falls)."""
    gaps = []
    for col, bound in (("penetration", 1 / 3), ("sliding", 1 / 2)):
        if not _floor_term(col, sim, base, bound)[1]:
            gaps.append(f"{col} {sim.physics[col]:.3f} mm vs the backbone's {base.physics[col]:.3f} mm")
    if gaps:
        added = all(base.physics[c] < FLOOR_RESOLUTION_MM for c in ("penetration", "sliding")
                    if any(g.startswith(c) for g in gaps))  # every missed term: the backbone had none
        what = ("add floor contact artefacts the backbone does not have" if added
                else "do not remove enough floor contact artefacts")
        gaps[-1] += (f": the adapters {what} at this alpha ({sim.alpha:g})"
                     + ("; see Table 2 for other scales" if sweep else ""))
    if sim.text and base.text:
        fid_s, fid_b = _mean(sim.text["fid"]), _mean(base.text["fid"])
        if fid_s > 1.2 * max(fid_b, 1e-12):
            gap = f"FID {fid_s:.1f} vs the backbone's {fid_b:.1f}"
            n_sim, n_truth = sim.samples * sim.replications, truth.samples * truth.replications if truth else 0
            if truth and truth.text and fid_s <= _mean(truth.text["fid"]) and n_truth >= n_sim:
                gap += (f" ({sim.samples} x {sim.replications} samples), both under the ground truth's own "
                        f"{_est(truth.text['fid'], 1)} ({truth.samples} x {truth.replications}): at this size FID "
                        "cannot resolve the bound")
            gaps.append(gap)
        dr = _mean(sim.text["r_precision_top3"]) - _mean(base.text["r_precision_top3"])
        if dr < -0.03:
            n = max(sim.samples * sim.replications, 1)
            coarse = (f" ({-dr * n:.0f} of {n} samples): one sample weighs {1 / n:.3f}, more than the 0.03 bound, so "
                      "this row cannot resolve it" if 1 / n > 0.03 else "")
            gaps.append(f"R-precision {dr:+.3f}{coarse}")
    return "; ".join(gaps)


def _wind_miss(w: dict[str, Any]) -> str:
    """Where a wind target's misses lie: for each setting at the strongest |w| with a drift against the wind, how
    many samples, and whether most seeds go against it there (the response has the wrong sign) or only a few do,
    the rest drifting with it (outliers)."""
    strongest = w["strongest"]
    parts = []
    for axis in ("x", "y"):
        for wind, drifts in zip(w[axis]["winds"], w[axis]["drift"]):
            if abs(wind) != strongest:
                continue
            along = np.asarray(drifts, dtype=float) * np.sign(wind)
            wrong = int((along <= 0).sum())  # sign_agreement counts strictly positive drifts as right
            if not wrong:
                continue
            # y is +Z of the canonical frame, the way the motion faces at its first frame
            facing = "" if axis == "x" else (" (against the first frame's facing)" if wind < 0 else " (from behind)")
            kind = ("the response has the wrong sign there" if 2 * wrong > along.size else
                    f"outliers: the median is {np.median(along):+.2f} m along the wind")
            parts.append(f"w_{axis} {wind:+g} N{facing}: {wrong} of {along.size} drift against the wind "
                         f"(down to {along.min():+.2f} m; {kind})")
    return "; ".join(parts) if parts else "no sample drifts against the wind"


def targets(results: EvalResults) -> list[tuple[str, str, bool | None, str]]:
    """(target, measured, met (None = no verdict: not measured, or not measured reliably), cause of a miss or of
    no verdict) for each target of the issue."""
    out: list[tuple[str, str, bool | None, str]] = []
    cause_model = _model_cause(results)
    rows = results.table1
    variants: list[str | None] = [None] + ([CATEGORICAL] if results.categorical else [])
    for variant, sampler in ((v, s) for v in variants for s in results.config.samplers):
        base, sim = _find(rows, "backbone", sampler), _find(rows, "simdiff", sampler, variant)
        who = "SimDiff" if variant is None else f"SimDiff {variant} ({results.categorical['name']})"
        name = f"{who} vs backbone ({sampler}): penetration <= 1/3, sliding <= 1/2, FID <= 1.2x, R-prec >= -0.03"
        cause_sim = cause_model if variant is None else ""  # the variant's adapters are its own
        if sim is None or base is None:
            out.append((name, "not measured", None, cause_sim or "no SimDiff row"))
            continue
        (pen, pen_ok), (slide, slide_ok) = (_floor_term(c, sim, base, bound)
                                            for c, bound in (("penetration", 1 / 3), ("sliding", 1 / 2)))
        measured = f"{pen}, {slide}"
        ok = pen_ok and slide_ok
        if sim.text and base.text:
            fid = _mean(sim.text["fid"]) / max(_mean(base.text["fid"]), 1e-12)
            dr = _mean(sim.text["r_precision_top3"]) - _mean(base.text["r_precision_top3"])
            measured += f", FID x{fid:.2f}, R-prec {dr:+.3f}"
            ok = ok and fid <= 1.2 and dr >= -0.03
        cause = ""
        if not ok:
            cause = cause_sim or ("SimDiff's samples equal the backbone's" if _same_outputs(sim, base) else
                                  _quality_gap(sim, base, sweep=variant is None, truth=_find(rows, "ground truth", None)))
        out.append((name, measured, ok, cause))
    resp = results.response
    if "skipped" in resp:
        for name in ("jump apex falls with |g| (Spearman rho <= -0.9 over seeds), longer flight in low gravity",
                     "drift follows the wind's sign in >= 95% of samples at |w| = 10 N",
                     "unseen low gravity + diagonal wind shows both effects"):
            out.append((name, "not measured", None, resp["skipped"]))
    else:
        for prompt, g in resp["gravity"].items():
            rhos = np.asarray(g["rho_per_seed"], dtype=float)
            flight = np.asarray(g["flight"]).mean(axis=1)
            gravs = list(g["gravities"])
            low, earth = flight[int(np.argmax(gravs))], flight[gravs.index(-9.81)] if -9.81 in gravs else np.nan
            mean_rho = float(np.nanmean(rhos)) if np.isfinite(rhos).any() else float("nan")
            ok = bool(np.isfinite(rhos).all() and mean_rho <= er.RHO_TARGET and low > earth)
            measured = (f"rho per seed: mean {_num(mean_rho, 2)} (min {_num(float(np.nanmin(rhos)) if np.isfinite(rhos).any() else None, 2)}, "
                        f"max {_num(float(np.nanmax(rhos)) if np.isfinite(rhos).any() else None, 2)}), "
                        f"rho of the seed mean {_num(g['rho_of_mean'], 2)}; flight {low:.2f} s at g {max(gravs):g} "
                        f"vs {earth:.2f} s at Earth")
            cause = ""
            if not ok:
                cause = cause_model or ("apex is the same at every gravity (no response)" if not np.isfinite(rhos).any()
                                        else "the model's response to gravity is weaker than the seed-to-seed spread")
            out.append((f"jump apex falls with |g| ({prompt!r}): rho <= -0.9, longer flight in low gravity",
                        measured, ok, cause))
        for prompt, w in resp["wind"].items():
            share = w["sign_agreement"]
            ok = share >= er.WIND_SIGN_TARGET
            cause = "" if ok else (cause_model or _wind_miss(w))
            out.append((f"drift follows the wind's sign at |w| = {w['strongest']:g} N ({prompt!r}): >= 95%",
                        f"{share:.0%} of {w['samples_at_strongest']} samples", ok, cause))
        u = resp["unseen"]
        both = u["both_effects"]
        ok = both >= 0.5 and np.mean(u["apex_gain"]) > 0 and np.mean(u["drift_along_wind"]) > 0
        calm = (f" (vs Earth without wind: {np.mean(u['apex_gain_vs_calm_earth']):+.3f} m)"
                if "apex_gain_vs_calm_earth" in u else "")
        out.append(("unseen combination (g -1.62, 10 N diagonal wind) shows both effects",
                    f"mean apex gain over Earth with the same wind {np.mean(u['apex_gain']):+.3f} m{calm}, mean "
                    f"drift along the wind over the same gravity without wind {np.mean(u['drift_along_wind']):+.3f} m; "
                    f"both in {both:.0%} of seeds", ok,
                    "" if ok else (cause_model or "one of the two effects is missing or inconsistent over seeds")))
    for sampler, claim in paper.SPEEDUP_CLAIM.items():
        ratio = results.timing["ratios"].get(sampler, {}).get("physdiff/simdiff")
        name = f"PhysDiff / SimDiff sampling time >= {claim:g} at {sampler}"
        if ratio is None:
            out.append((name, "not measured", None, cause_model or "no SimDiff"))
            continue
        t = results.timing
        per = t["per_sample_s"][sampler]
        if per["simdiff"] < per["backbone"]:
            # SimDiff is the backbone's network plus adapters: measured faster than the backbone, the machine was
            # busier while the backbone was timed, and no ratio of this run is evidence either way.
            out.append((name, f"{ratio:.1f}x", None,
                        f"timing disturbed: SimDiff (the backbone plus adapters) measured {per['simdiff']:.1f} s "
                        f"against the backbone's {per['backbone']:.1f} s "
                        f"({per['simdiff'] / per['backbone']:.2f}x); rerun the timing on a quiet machine"))
            continue
        ok = ratio >= claim
        refused = (f"; {t['projections_refused']} of the timed projections were refused by the simulator "
                   "(malformed x0), which makes PhysDiff look cheaper" if t.get("projections_refused") else "")
        cause = "" if ok else (f"PhysDiff adds 4 {t['projection_mode']} physics projections "
                               f"({t['projection_s_per_sample']:.1f} s) to the backbone's {per['backbone']:.1f} s, "
                               f"while SimDiff takes {per['simdiff']:.1f} s "
                               f"({per['simdiff'] / per['backbone']:.2f}x the backbone: the adapters' share of a "
                               f"small network): the ratio reaches {claim:g} only if the projections take "
                               f"{claim:g} x SimDiff's time minus the backbone's, "
                               f"{claim * per['simdiff'] - per['backbone']:.1f} s{refused}")
        out.append((name, f"{ratio:.1f}x", ok, cause))
    first = results.timing.get("first_sample_s")
    if first is not None:
        out.append(("first sample from a fresh process in under a minute", f"{first:.1f} s", first < 60.0,
                    "" if first < 60.0 else "model and text-encoder loading"))
    return out


# ------------------------------------------------------------------------------------------- the page

def _table1_md(results: EvalResults) -> list[str]:
    lines = [HEADER, "|" + "---|" * 12]
    for row in results.table1:
        lines.append(_row_md(row))
        ref = paper.TABLE1.get((row.method, row.sampler))
        if ref is not None:
            # The paper's Table 1 SimDiff is its binary setting ("Binary Physical Plausibility": 18,201 tracked
            # HumanML3D motions); its continuous model is only in the generalisation figure.
            lines.append(_paper_md(ref, "paper (HumanML3D, binary setting)" if row.method == "simdiff"
                                   else "paper (HumanML3D)"))
    return lines


def _table2_md(results: EvalResults) -> list[str]:
    lines = [HEADER, "|" + "---|" * 12]
    for row in results.table2:
        lines.append(_row_md(row))
        ref = paper.TABLE2.get(round(row.alpha, 2)) if row.alpha else None
        if ref is not None:
            lines.append(_paper_md(ref, f"paper alpha {row.alpha:g}"))
    return lines


def _timing_md(timing: dict[str, Any]) -> list[str]:
    lines = ["| sampler | backbone s | SimDiff s | PhysDiff s | PhysDiff / SimDiff | SimDiff / backbone |",
             "|---|---:|---:|---:|---:|---:|"]
    for sampler, t in timing["per_sample_s"].items():
        r = timing["ratios"][sampler]
        label = sampler + (" (extrapolated)" if sampler == "ddpm1000" else "")
        lines.append(f"| {label} | {t['backbone']:.2f} | {_num(t.get('simdiff'), 2)} | {t['physdiff']:.2f} | "
                     f"**{_ratio(r.get('physdiff/simdiff'), 1)}** | {_ratio(r.get('simdiff/backbone'), 2)} |")
    return lines


def _few_entries(results: Any) -> str:
    """A warning when the split is smaller than a replication's draws: entries repeat, and the text metrics (R
    precision's batches of 32, FID, Diversity) are not comparable with a full split's."""
    entries, samples = results.data["entries"], results.config.samples
    if entries >= samples:
        return ""
    return (f"; **fewer than the {samples} samples a replication draws, so entries repeat and R-precision, FID and "
            f"Diversity are not comparable with a full split's**")


def guidance_used(results: Any, info: dict[str, Any] | None = None) -> float:
    """The guidance scale a model's rows sampled with: the run's, else the model's default (``info``: that model's
    entry, default the evaluated one; results written before models had a default sampled with MDM's 2.5)."""
    if results.config.guidance is not None:
        return float(results.config.guidance)
    return float((results.model if info is None else info).get("default_guidance", MDM_GUIDANCE))


def _categorical_md(results: Any) -> str:
    info = results.categorical
    if info is None:
        return ""
    return (f"; SimDiff ({CATEGORICAL}) = `{info['name']}`, the binary setting's variant (one class, 'tracked "
            f"under Earth'), at its default alpha {info['default_alpha']:g} and guidance "
            f"{guidance_used(results, info):g}, on the same captions, crops and noise")


def _workers(n: int) -> str:
    return "" if n == 1 else f" in each of {n} worker processes"


def write_report(results: EvalResults, out_dir: str | Path, command: str = "simdiff-eval") -> Path:
    """Write README.md, the PNG plots and results.json into ``out_dir``; returns the README's path."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    # The measurements first: a page that fails to render must not cost an hour of measuring
    # (re-render with ``simdiff-eval --from-results``).
    (out / RESULTS_FILE).write_text(json.dumps(_jsonable(results.to_dict()), indent=1))
    cfg, model = results.config, results.model
    plots: dict[str, str] = {}
    if results.table2:
        plots["sweep"] = plot_sweep(results.table2, out / "alpha_sweep.png").name
    if "skipped" not in results.response:
        plots["gravity"] = plot_gravity(results.response, out / "apex_vs_gravity.png").name
        plots["wind"] = plot_wind(results.response, out / "drift_vs_wind.png").name
        plots["unseen"] = plot_unseen(results.response["unseen"], out / "unseen_combination.png").name
    plots["timing"] = plot_timing(results.timing, out / "inference_time.png").name

    total = sum(results.wall_s.values())
    status = " (PROVISIONAL model)" if model["provisional"] else ""
    lines = [f"# SimDiff evaluation: `{model['name']}`{status}", "",
             f"Made by `{command}` in {total / 60:.1f} min on {results.machine['platform']}"
             f"{', ' + results.machine['cpu'] if 'cpu' in results.machine else ''} "
             f"(torch {results.machine['torch']}, {results.machine['threads']} thread(s)"
             f"{_workers(results.machine.get('workers', 1))}, "
             f"GPU: {'yes' if results.machine['gpu'] else 'no'}); "
             f"{'**quick mode** (ddim50 only, few alphas and seeds)' if cfg.quick_mode else 'full sizes'}, "
             f"{cfg.samples} samples x {cfg.replications} replication(s) per Table 1 row.",
             f"Data: the `{results.data['split']}` split of `{results.data['root']}` ({results.data['entries']} "
             f"captioned entries){_few_entries(results)}, scored with " + (
                 "the bundled text-motion evaluator (T2M architecture trained on the built-in library): its numbers "
                 "compare rows of this page with each other, **not** with the paper's HumanML3D numbers quoted in "
                 "italics, which use the official evaluator and data."
                 if results.data.get("evaluator", "bundled") == "bundled" else
                 f"the evaluator `{results.data['evaluator']}` (T2M architecture; the paper's rows in italics are "
                 f"comparable only if it is the official one and the data is HumanML3D's)."), "",
             f"Model: d {model['backbone']['latent_dim']}, {model['backbone']['num_layers']} layers, text "
             f"{model['backbone']['text_encoder']}; adapters: "
             f"{model['adapters']['sim_encoder'] + ', default alpha ' + format(model['default_alpha'], 'g') if model['adapters'] else 'none'}"
             f"; classifier-free guidance {guidance_used(results):g}"
             f"{' (the model' + chr(39) + 's default)' if cfg.guidance is None else ''}; meta: `{json.dumps(model['meta'])[:300]}`.", ""]
    lines += ["## Targets", "", "| target | measured | verdict | gap and cause |", "|---|---|---|---|"]
    for name, measured, ok, cause in targets(results):
        verdict = "no verdict" if ok is None else ("**met**" if ok else "**missed**")
        lines.append("| " + " | ".join(c.replace("|", "\\|") for c in (name, measured, verdict, cause)) + " |")
    lines += ["", "## Table 1 analogue", "",
              f"SimDiff at the checkpoint's default alpha, g = -9.81, no wind"
              f"{_categorical_md(results)}; PhysDiff = the backbone with the "
              f"physics projection ({cfg.projection_mode} controller mode) at End4/Space1 (ddim50) or steps "
              f"[60, 40, 20, 0] (ddpm1000). N x R = samples x replications (mean ± 1.96 std/sqrt(R) when R > 1); "
              f"physics metrics pooled over every frame of every sample (CLoSD protocol, HumanML3D floor). "
              f"Tracked = share of the first {cfg.tracked_samples} samples the controller tracks under Earth "
              f"({cfg.projection_mode} mode); refused = not a rigid skeleton or a teleporting root. Diversity uses "
              f"min(300, N) pairs; FID from {cfg.samples} or fewer samples in a 128-d space is biased upward, so "
              "the ground-truth row (a second independent draw of the split) is the floor for that N.", ""]
    lines += _table1_md(results)
    notes = [f"- {_method_name(r)} {r.sampler}: {r.note}" for r in results.table1 if r.note]
    lines += [""] + notes + ([""] if notes else [])
    lines += ["## Table 2 analogue: adapter scale", ""]
    if results.table2:
        lines += [f"SimDiff, ddim50, {cfg.sweep_samples} samples, the same captions, crops and noise at every "
                  "alpha (alpha 0 is the backbone).", ""] + _table2_md(results)
        lines += ["", f"![alpha sweep]({plots['sweep']})", ""]
    else:
        lines += [f"Not measured: {_model_cause(results)}.", ""]
    lines += ["## Environment response", ""]
    if "skipped" in results.response:
        lines += [f"Not measured: {results.response['skipped']}.", ""]
    else:
        resp = results.response
        lines += [f"SimDiff at alpha {resp['alpha']:g}, ddim50, {cfg.response_seconds:g} s, {resp['seeds']} seeds; "
                  "every gravity and wind of one prompt starts from the same noise, so the curves show the "
                  "condition's effect. Apex = highest pelvis above the clip's lowest joint; flight = longest span "
                  "with every foot joint 12 cm above it; drift = final pelvis displacement minus the same seed's "
                  "without wind.", "", f"![apex vs gravity]({plots['gravity']})", "",
                  "| prompt | apex (m) per gravity, seed mean | Spearman rho per seed | rho of the mean |",
                  "|---|---|---|---|"]
        for prompt, g in resp["gravity"].items():
            apex = np.asarray(g["apex"]).mean(axis=1)
            pairs = ", ".join(f"{gv:g}: {a:.3f}" for gv, a in zip(g["gravities"], apex))
            rhos = ", ".join(_num(r, 2) for r in g["rho_per_seed"])
            lines.append(f"| {prompt} | {pairs} | {rhos} | {_num(g['rho_of_mean'], 2)} |")
        lines += ["", f"![drift vs wind]({plots['wind']})", "",
                  "| prompt | right sign at the strongest wind | mean drift per w_x | mean drift per w_y |",
                  "|---|---|---|---|"]
        for prompt, w in resp["wind"].items():
            dx = ", ".join(f"{v:g}: {np.mean(d):+.3f}" for v, d in zip(w["x"]["winds"], w["x"]["drift"]))
            dy = ", ".join(f"{v:g}: {np.mean(d):+.3f}" for v, d in zip(w["y"]["winds"], w["y"]["drift"]))
            lines.append(f"| {prompt} | {w['sign_agreement']:.0%} of {w['samples_at_strongest']} | {dx} | {dy} |")
        u = resp["unseen"]
        lines += ["", f"Unseen combination ({u['prompt']!r}, g {u['gravity']:g}, wind ({u['wind'][0]:g}, "
                  f"{u['wind'][1]:g}) N, never seen together in training): apex gain over Earth with the same wind per seed "
                  f"{', '.join(f'{a:+.3f}' for a in u['apex_gain'])} m; drift along the wind over the same gravity "
                  f"without wind {', '.join(f'{d:+.3f}' for d in u['drift_along_wind'])} m.", "",
                  f"![unseen combination]({plots['unseen']})", ""]
    t = results.timing
    lines += ["## Inference time per sample (batch 1)", "",
              f"{t['frames']} frames, {t['prompt']!r}, guidance {guidance_used(results):g}, fp32, {t['torch_threads']} torch "
              f"thread(s){_physics_threads(t)}; each of {t['repeats']} repeat(s) runs every method once, back to back (order rotated), "
              "and the table shows medians, so the ratios are measured side by side on the same (shared, noisy) "
              f"machine. ddpm1000 is extrapolated: {t['ddpm_steps_timed']} real steps of a respaced DDPM chain "
              "(the same network call per step) scaled to 1000, and PhysDiff's ddpm1000 time is the backbone's "
              f"1000 steps plus the 4 projections measured in its ddim50 runs ({t['projection_s_per_sample']:.2f} s "
              f"per sample, {t['projection_mode']} mode).", ""] + _timing_md(t)
    if t.get("first_sample_s") is not None:
        lines += ["", f"First sample in a fresh Python process (import, model and text-encoder load, one ddim50 "
                  f"sample of 6 s): {t['first_sample_s']:.1f} s."]
    lines += ["", f"![inference time]({plots['timing']})", "",
              "## Sizes and wall time", "", "| section | wall s |", "|---|---:|"]
    lines += [f"| {k} | {v:.0f} |" for k, v in results.wall_s.items()]
    lines += ["", f"Configuration: `{json.dumps(_jsonable(results.config))}`", "",
              f"Everything measured: [{RESULTS_FILE}]({RESULTS_FILE}).", ""]
    path = out / REPORT_FILE
    path.write_text("\n".join(lines))
    return path


def _physics_threads(timing: dict[str, Any]) -> str:
    """The projections' rollout threads, where the results record them (runs before 2026-12-18 did not: their
    projections ran on their mode's 2 threads, their networks on the torch threads shown)."""
    n = timing.get("physics_threads")
    return "" if n is None else f" and {n} MuJoCo rollout thread(s) (every method on the same cores)"


def _jsonable(obj: Any) -> Any:
    import dataclasses

    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return _jsonable(dataclasses.asdict(obj))
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return None if not math.isfinite(float(obj)) else float(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
