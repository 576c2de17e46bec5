"""The founding paper's conclusions, checked against a finished study (run by run_demo.py).

For each conclusion it computes the figures that support or refute it from the cases'
result.h5 files and writes a Markdown section (`conclusions.md` in the demo output)."""
from __future__ import annotations

import json
import math
import pathlib

import h5py
import numpy as np

import figure3


def load(result: pathlib.Path) -> dict:
    with h5py.File(result, "r") as f:
        s = {k: f["series"][k][:] for k in f["series"]}
        job = json.loads(f.attrs["job"])
    s["job"] = job
    return s


def at(s: dict, name: str, t: float) -> float:
    return float(np.interp(t, s["time"], s[name]))


def describe(job: dict) -> tuple[str, bool]:
    r = job["restitution"]
    model = f"e = {r['e']}" if r["model"] == "constant" else f"Higa (e_max {r.get('e_max')}, v_c {r.get('v_c')} m/s)"
    return model, job["material"]["friction"] > 0


def _percent(share: float) -> str:
    """A share as a percentage; '-' where no contact was counted."""
    return "-" if math.isnan(share) else f"{100 * share:.0f} %"


def _span(shares: list[float]) -> str:
    """The range of some shares as percentages ('80 % to 96 %', or one value)."""
    lo, hi = _percent(min(shares)), _percent(max(shares))
    return lo if lo == hi else f"{lo} to {hi}"


def conclusions(cases: list[tuple[str, pathlib.Path]]) -> str:
    runs = []
    for label, path in cases:
        s = load(path)
        model, frictional = describe(s["job"])
        runs.append({"label": label, "model": model, "frictional": frictional, "s": s,
                     "impacts": figure3.load(label, frictional, path)})
    out = ["## The paper's conclusions against our runs", ""]
    for frictional in (False, True):
        group = [r for r in runs if r["frictional"] == frictional]
        if not group:
            continue
        kind = "frictional (mu = 0.3)" if frictional else "frictionless"
        fixed = [r for r in group if r["model"].startswith("e =")]
        higa = [r for r in group if r["model"].startswith("Higa")]
        out.append(f"### {kind.capitalize()}")
        out.append("")
        # 1. Fixed e: large scatter of kinetic energy.
        end = float(group[0]["s"]["time"][-1])
        ts = [t for t in (0.25, 0.3, 0.35, 0.4) if t < end] + [end]
        out.append("| case | " + " | ".join(f"KE at {t:.2f} s (J)" for t in ts) + " | dissipated, normal damping (J) | dissipated, friction (J) |")
        out.append("|---|" + "---|" * (len(ts) + 2))
        for r in group:
            s = r["s"]
            out.append(f"| {r['model']} | " + " | ".join(f"{at(s, 'kinetic_energy', t):.3g}" for t in ts)
                       + f" | {s['dissipated_normal_damping'][-1]:.1f} | {s['dissipated_friction_slip'][-1]:.1f} |")
        out.append("")
        if len(fixed) >= 2:
            t = min(0.35, end)
            kes = [at(r["s"], "kinetic_energy", t) for r in fixed]
            factor = max(kes) / max(min(kes), 1e-30)
            out.append(f"- *Fixed e yields a large scatter of kinetic energy*: at t = {t} s the fixed-e cases span "
                       f"{min(kes):.3g} to {max(kes):.3g} J, a factor {factor:.1f}. "
                       f"{'**Supported.**' if factor >= 3 else '**Not supported** (a factor below 3).'}")
        # 2. Velocity dependence shows after rebounds: Higa vs the fixed e closest to e_max.
        if higa and fixed:
            h = higa[0]["s"]
            ref = min(fixed, key=lambda r: abs(float(r["model"].split("=")[1]) - 0.89))
            s = ref["s"]
            rel = np.abs(h["kinetic_energy"] - np.interp(h["time"], s["time"], s["kinetic_energy"])) / np.maximum(
                np.interp(h["time"], s["time"], s["kinetic_energy"]), 1e-12)
            ground = h["wall_contacts"]
            first_contact = float(h["time"][np.argmax(ground > 0)]) if np.any(ground > 0) else math.nan
            depart = float(h["time"][np.argmax(rel > 0.05)]) if np.any(rel > 0.05) else math.nan
            out.append(f"- *Velocity dependence shows after rebounds*: the Higa case and {ref['model']} agree to 5 % "
                       f"until t = {depart:.3f} s; the first particles reach the ground at t = {first_contact:.3f} s, so the "
                       f"curves part only once particles have hit the ground and rebounded. "
                       f"{'**Supported.**' if depart >= first_contact else '**Not supported.**'}")
            hi = higa[0]["impacts"]
            if hi is not None:
                e_max = float(higa[0]["s"]["job"]["restitution"].get("e_max", 0.89))
                v_c = float(higa[0]["s"]["job"]["restitution"].get("v_c", 0.5))
                parts = []
                for phase in figure3.PHASES:
                    n = hi.speed[phase]["pair"] + hi.speed[phase]["wall"]
                    if n.sum():
                        parts.append(f"{phase} the bed forms {100 * (1 - figure3.share_below(n, v_c)):.0f} % of "
                                     f"{int(n.sum()):,} new contacts")
                out.append(f"  Figure 3: contacts that began above v_c = {v_c} m/s, where the Higa profile lowers e "
                           f"below e_max = {e_max}: " + "; ".join(parts) + ".")
        # 3. The biggest differences are in the dilute region.
        if len(group) >= 2:
            t = group[0]["s"]["time"]
            kes = np.array([np.interp(t, r["s"]["time"], r["s"]["kinetic_energy"]) for r in group])
            phi = np.array([np.interp(t, r["s"]["time"], r["s"]["packing_fraction_p99"]) for r in group]).mean(axis=0)
            spread = (kes.max(axis=0) - kes.min(axis=0)) / np.maximum(kes.mean(axis=0), 1e-12)
            k = int(np.argmax(np.where(kes.mean(axis=0) > 1e-3 * kes.max(), np.abs(kes.max(axis=0) - kes.min(axis=0)), 0)))
            phis = np.array([np.interp(t, r["s"]["time"], r["s"]["packing_fraction_p99"]) for r in group])
            kp = int(np.argmax(phis.max(axis=0) - phis.min(axis=0)))
            dilute_ke = phi[k] < 0.9 * phi[-1]
            dilute_phi = phi[kp] < 0.9 * phi[-1]
            verdict = ("**Supported.**" if dilute_ke and dilute_phi else
                       "**Partly supported.**" if dilute_ke or dilute_phi else "**Not supported.**")
            out.append(f"- *The biggest differences are in the dilute region*: the largest absolute spread of kinetic "
                       f"energy between cases is at t = {t[k]:.3f} s, where the mean packing fraction (p99 height) is "
                       f"{phi[k]:.3f} (final: {phi[-1]:.3f}; relative spread of kinetic energy there {spread[k]:.2f}); "
                       f"the packing fractions differ most ({phis[:, kp].max() - phis[:, kp].min():.3f}) at "
                       f"t = {t[kp]:.3f} s, at a mean packing fraction of {phi[kp]:.3f}. {verdict}")
        # 4. Free fall: impact speeds below about 1 m/s.
        s0 = group[0]["s"]
        job = s0["job"]
        base = job["insertion"]["base_height"]
        radius = job["insertion"]["radius"]
        g = job["gravity"]
        v_low = math.sqrt(2 * g * (base - radius))
        peak = float(np.max(s0["mean_speed"]))
        t_peak = float(s0["time"][np.argmax(s0["mean_speed"])])
        counted = [r for r in group if r["impacts"] is not None]
        # With impact statistics the verdict rests on the counted contacts (below); the
        # ground impact of the lowest layer is then only the context.
        ground_verdict = ("The verdict rests on the contacts counted at first touch:" if counted else
                          "**Supported.**" if v_low < 1.0 else
                          "**Not supported** for this cloud: the paper must count speeds relative to the bed, "
                          "or a lower cloud.")
        out.append(f"- *Free fall gives low impact speeds, below about 1 m/s*: the lowest layer falls "
                   f"{base - radius:.3f} m and hits the ground at {v_low:.2f} m/s; the mean speed peaks at "
                   f"{peak:.2f} m/s at t = {t_peak:.2f} s and the fastest particle reaches "
                   f"{float(np.max(s0['max_speed'])):.2f} m/s (higher layers fall further). {ground_verdict}")
        if counted:
            rows = []
            for r in counted:
                c = r["impacts"]
                cells = [f"{_percent(figure3.share_below(c.speed[ph]['pair'], 1.0))} / "
                         f"{_percent(figure3.share_below(c.speed[ph]['wall'], 1.0))}" for ph in figure3.PHASES]
                rows.append(f"| {r['model']} | {c.bounds[0]:.3f} s, {c.bounds[1]:.3f} s | " + " | ".join(cells) + " |")
            before = [figure3.share_below(r["impacts"].speed["before"]["pair"], 1.0) for r in counted]
            after = [figure3.share_below(r["impacts"].speed["after"]["pair"], 1.0) for r in counted]
            out.append("")
            out.append("  Counted per contact at first touch (Figure 3a; particle-particle / particle-wall, share of new "
                       "contacts with normal approach speed below 1 m/s):")
            out.append("")
            out.append("  | case | phases end (KE peak, KE below a tenth) | before | during | after |")
            out.append("  |---|---|---|---|---|")
            out.extend("  " + row for row in rows)
            out.append("")
            # Per case: does a majority of the particle-particle contacts that begin before
            # the bed forms begin below 1 m/s? (A case with no such contacts has no say.)
            said = [(r["model"], b) for r, b in zip(counted, before) if not math.isnan(b)]
            slow = [m for m, b in said if b >= 0.5]
            fast = [m for m, b in said if b < 0.5]
            shown = [b for _, b in said] or [float("nan")]
            verdict = ("**Supported**: in every case most contacts that begin in the free fall begin below 1 m/s, "
                       "although the lowest layer meets the ground faster." if said and not fast else
                       "**Not supported**: in every case most contacts in the free fall begin faster than 1 m/s."
                       if said and not slow else
                       f"**Partly supported**: most begin below 1 m/s except with {', '.join(fast)}." if said else
                       "No contacts began before the bed formed: nothing to count.")
            later = [a for a in after if not math.isnan(a)] or [float("nan")]
            out.append(f"  Before the bed forms (the free fall and the first impacts), {_span(shown)} of the "
                       f"particle-particle contacts begin below 1 m/s, and {_span(later)} after. "
                       f"Counted this way, {verdict}")
        out.append("")
    # 5. Friction reduces normal damping.
    pairs = []
    for r in runs:
        if r["frictional"]:
            twin = [q for q in runs if not q["frictional"] and q["model"] == r["model"]]
            if twin:
                pairs.append((r["model"], twin[0]["s"]["dissipated_normal_damping"][-1],
                              r["s"]["dissipated_normal_damping"][-1], r["s"]["dissipated_friction_slip"][-1]))
    if pairs:
        out.append("### Friction and normal damping")
        out.append("")
        out.append("| case | normal damping, frictionless (J) | normal damping, frictional (J) | friction slip, frictional (J) |")
        out.append("|---|---|---|---|")
        for m, a, b, c in pairs:
            out.append(f"| {m} | {a:.1f} | {b:.1f} | {c:.1f} |")
        reduced = sum(1 for _, a, b, _ in pairs if b < a)
        out.append("")
        out.append(f"- *Dissipative damping is reduced by tangential friction*: normal damping dissipates less with "
                   f"friction in {reduced} of {len(pairs)} cases, friction taking over part of the dissipation. "
                   f"{'**Supported.**' if reduced == len(pairs) else '**Partly supported.**'}")
        out.append("")
    return "\n".join(out) + "\n"
