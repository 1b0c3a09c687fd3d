"""The study's report: ``report.md`` and a self-contained ``report.html``.

Both are rendered from one list of blocks (headings, paragraphs, lists, tables, figures,
charts), so they say the same thing. The HTML is one self-contained file that works offline:
every figure is a base64 PNG that enlarges on a click, the time series are interactive charts
(zoom, pan, values on hover) drawn by a small script embedded with its style sheet
(``_report_assets/``), headings carry anchors listed in a table of contents, verdicts are
coloured badges and the symbols of the text are set as such (``K_hat`` as K̂, ``>=`` as ≥).
Inline markup in the text: ```code``` and ``**bold**``.

The report states the set-up, every reproduction decision of the project (the paper leaves them
open), the metrics of every run, and whether each claim of the paper holds on the numbers of
this run, per case and noise variant, with the criterion and the numbers that decide it.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Mapping
from importlib import resources
from pathlib import Path

from ..cases import paper
from ..controllers import registry

__all__ = ["render", "render_scenario_run", "scenario_winners", "blocks_to_markdown",
           "blocks_to_html"]

_VERDICT_MARK = {"holds": "holds", "partly holds": "partly holds",
                 "does not hold": "does not hold", "not evaluated": "not evaluated"}


# -- the document model ---------------------------------------------------------------------

def _h(level: int, text: str):
    return ("h", level, text)


def _p(text: str):
    return ("p", text)


def _ul(items):
    return ("ul", list(items))


def _table(header, rows, note: str = ""):
    return ("table", list(header), [list(r) for r in rows], note)


def _fig(rel_path: str, png: bytes | None, caption: str):
    return ("img", rel_path, png, caption)


def _charts(key: str, charts: list, colors: Mapping):
    """Interactive charts of a set's time series (HTML only; the Markdown says where they
    are)."""
    return ("charts", key, charts, dict(colors))


def _inline_md(text: str) -> str:
    return text


#: Plain-text symbols of the report and how the HTML sets them (outside code spans).
_SYMBOLS = ((r"\bh - h_hat\b", "h − ĥ"), (r"\bh_hat\b", "ĥ"), (r"\bK_hat\b", "K̂"),
            (r"\bK_min\b", "K<sub>min</sub>"), (r"\bK_max\b", "K<sub>max</sub>"),
            (r"\bq_d\b", "q<sub>d</sub>"), (r"\btau\b", "τ"), (r"\bDelta\b", "Δ"),
            (r"\bM_bar\b", "M̄"), (r"&gt;=", "≥"), (r"&lt;=", "≤"), (r"\+-", "±"))
#: CSS class of each verdict's badge.
_BADGE = {"holds": "v-holds", "partly holds": "v-partly", "does not hold": "v-not",
          "not evaluated": "v-none"}
_NUMERIC = re.compile(r"^[\s\d.,:;/%+\-−e()]*\d[\s\d.,:;/%+\-−e()]*$|^n/a$|^—$")


def _symbols(text: str) -> str:
    for pattern, repl in _SYMBOLS:
        text = re.sub(pattern, repl, text)
    return text


def _badge(verdict: str) -> str:
    return f'<span class="badge {_BADGE[verdict]}">{verdict}</span>'


def _inline_html(text: str) -> str:
    out = html.escape(text, quote=False)
    parts = re.split(r"(`[^`]+`)", out)
    out = "".join(f"<code>{p[1:-1]}</code>" if p.startswith("`") and p.endswith("`") and
                  len(p) > 1 else _symbols(p) for p in parts)
    out = re.sub(r"\*\*(" + "|".join(_BADGE) + r")\*\*", lambda m: _badge(m.group(1)), out)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", out)


def _cell_html(cell) -> str:
    """A table cell: a verdict as its badge, a number (or a joint 1 / joint 2 pair) aligned
    right, text aligned left."""
    text = str(cell)
    if text in _BADGE:
        return f"<td>{_badge(text)}</td>"
    cls = ' class="num"' if _NUMERIC.match(text) else ""
    return f"<td{cls}>{_inline_html(text)}</td>"


def _slug(text: str, seen: set) -> str:
    base = re.sub(r"[^a-z0-9]+", "-", re.sub(r"`|\*", "", text).lower()).strip("-")[:60]
    slug, k = base or "section", 2
    while slug in seen:
        slug, k = f"{base}-{k}", k + 1
    seen.add(slug)
    return slug


def _asset(name: str) -> str:
    return resources.files(__package__).joinpath("_report_assets", name).read_text("utf-8")


def _md_cell(text) -> str:
    return str(text).replace("|", "\\|")


def blocks_to_markdown(blocks) -> str:
    """Markdown (GitHub flavour) of a block list."""
    out = []
    for block in blocks:
        kind = block[0]
        if kind == "h":
            out.append("#" * block[1] + " " + block[2])
        elif kind == "p":
            out.append(_inline_md(block[1]))
        elif kind == "ul":
            out.append("\n".join(f"- {_inline_md(item)}" for item in block[1]))
        elif kind == "table":
            header, rows, note = block[1], block[2], block[3]
            lines = ["| " + " | ".join(_md_cell(h) for h in header) + " |",
                     "|" + "|".join(["---"] * len(header)) + "|"]
            lines += ["| " + " | ".join(_md_cell(c) for c in row) + " |" for row in rows]
            if note:
                lines += ["", f"*{note}*"]
            out.append("\n".join(lines))
        elif kind == "charts":
            out.append(f"*Interactive charts of {block[1]}'s tracking errors and torques: "
                       "see report.html.*")
        elif kind == "img":
            if block[1].lower().endswith((".png", ".svg")):
                out.append(f"![{block[3]}]({block[1]})\n\n*{block[3]}*")
            else:  # a PDF cannot be shown inline: link it
                out.append(f"[Figure ({Path(block[1]).suffix[1:].upper()}): {block[3]}]"
                           f"({block[1]})")
        else:
            raise AssertionError(kind)
    return "\n\n".join(out) + "\n"





def blocks_to_html(blocks, title: str) -> str:
    """A self-contained HTML page of a block list: figures embedded as base64 PNG, charts as
    JSON drawn by the embedded script, a table of contents of the headings."""
    body, toc, seen = [], [], set()
    for block in blocks:
        kind = block[0]
        if kind == "h":
            level, text = block[1], block[2]
            if level == 1:
                body.append(f"<h1>{_inline_html(text)}</h1>")
                body.append("<!--toc-->")
                continue
            slug = _slug(text, seen)
            body.append(f'<h{level} id="{slug}">{_inline_html(text)}'
                        f'<a class="anchor" href="#{slug}" aria-label="link">#</a></h{level}>')
            if level <= 3:
                toc.append((level, slug, text))
        elif kind == "p":
            body.append(f"<p>{_inline_html(block[1])}</p>")
        elif kind == "ul":
            items = "".join(f"<li>{_inline_html(i)}</li>" for i in block[1])
            body.append(f"<ul>{items}</ul>")
        elif kind == "table":
            header, rows, note = block[1], block[2], block[3]
            head = "".join(f"<th>{_inline_html(str(h))}</th>" for h in header)
            trs = "".join("<tr>" + "".join(_cell_html(c) for c in row) + "</tr>"
                          for row in rows)
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{trs}</tbody></table>")
            if note:
                body.append(f'<p class="note">{_inline_html(note)}</p>')
        elif kind == "img":
            rel, png, caption = block[1], block[2], block[3]
            if png is not None:
                src = "data:image/png;base64," + base64.b64encode(png).decode("ascii")
            else:
                src = html.escape(rel)
            body.append(f'<figure><img src="{src}" alt="{html.escape(caption)}" '
                        f'title="click to enlarge"><figcaption>{_inline_html(caption)}'
                        "</figcaption></figure>")
        elif kind == "charts":
            body.append(_charts_html(block[1], block[2], block[3], seen))
        else:
            raise AssertionError(kind)
    nav = _toc_html(toc)
    page = "\n".join(nav if b == "<!--toc-->" else b for b in body)
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{html.escape(title)}</title><style>{_asset('report.css')}</style>"
            f"</head><body>\n{page}\n<script>{_asset('report.js')}</script>\n</body></html>\n")


def _toc_html(toc) -> str:
    items, open_sub = [], False
    for level, slug, text in toc:
        link = f'<a href="#{slug}">{_inline_html(text)}</a>'
        if level == 2:
            if open_sub:
                items.append("</ul></li>")
                open_sub = False
            items.append(f"<li>{link}")
            items.append("<ul>")
            open_sub = True
        else:
            items.append(f"<li>{link}</li>")
    if open_sub:
        items.append("</ul></li>")
    html_items = "".join(items).replace("<ul></ul>", "")
    return f'<nav class="toc"><strong>Contents</strong><ul>{html_items}</ul></nav>'


def _charts_html(key: str, charts: list, colors: Mapping, seen: set) -> str:
    """A legend and one canvas per chart, with the chart's data as JSON (``</`` escaped so
    that it cannot end the script element)."""
    names = list(charts[0]["series"]) if charts else []
    legend = "".join(f'<span><i style="background:{colors.get(n, "#555")}"></i>'
                     f"{html.escape(n)}</span>" for n in names)
    parts = [f'<div class="chart"><p class="note">Interactive: wheel to zoom the time axis, '
             f"drag to pan, double-click for the whole run, hover for the values. Each curve "
             f"keeps the smallest and largest sample of every pixel column, so no peak is "
             f'lost.</p><p class="legend">{legend}</p>']
    for chart in charts:
        cid = _slug(f"chart-{key}-{chart['id']}", seen)
        data = json.dumps({**chart, "colors": {n: colors.get(n, "#555") for n in names}},
                          separators=(",", ":")).replace("</", "<\\/")
        parts.append(f'<canvas data-chart="{cid}" width="1100" height="230"></canvas>'
                     f'<script type="application/json" id="{cid}">{data}</script>')
    parts.append("</div>")
    return "".join(parts)


# -- formatting helpers ---------------------------------------------------------------------

def _num(x, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    x = float(x)
    if x == 0.0:
        return "0"
    if abs(x) >= 1e4 or abs(x) < 1e-3:
        return f"{x:.{digits - 1}e}"
    return f"{x:.{digits}g}"


def _deg(x) -> str:
    return "n/a" if x is None else _num(math.degrees(x))


def _pair(values, fn=_num) -> str:
    return " / ".join(fn(x) for x in values)


def _arm_text() -> str:
    a = paper.ARM_PARAMS
    return (f"two-link planar arm, point masses at the link tips, angles from the horizontal, "
            f"gravity in the plane of motion: l1 = {a['l1']:g} m, l2 = {a['l2']:g} m, "
            f"m1 = {a['m1']:g} kg, m2 = {a['m2']:g} kg, g = {a['g']:g} m/s^2, viscous friction "
            f"Fv = {a['Fv']:g} N m s/rad and Coulomb friction Fc = {a['Fc']:g} N m per joint")


def _gains_text() -> str:
    g = paper.PAPER_GAINS
    return ", ".join(f"{k} = {g[k]:g}" for k in ("k", "a", "rho1", "rho2", "beta", "eta",
                                                 "Delta", "K_min", "K_max", "phi", "M_bar"))


# -- the report ------------------------------------------------------------------------------

def render(document: Mapping, out) -> tuple[str, str]:
    """The Markdown and HTML text of the report of a study.

    Args:
        document: the study as plain data (:func:`tdcontrol.studies.reproduce.report_document`):
            ``version``, ``wall_time``, ``duration``, ``seed``, ``claims``, ``thresholds``,
            ``paper_controllers``, ``roles``, ``setup``, and ``sets`` / ``robots`` /
            ``task_robots``, one entry per written set (its metrics ``document``,
            ``figures``, ``peaks``...).
        out: the output directory (figure links in the entries are relative to it).

    Returns:
        ``(markdown, html)``.
    """
    out = Path(out)
    study = document
    claims = study["claims"]
    blocks = [_h(1, "Reproduction of the paper's comparative study")]
    blocks.append(_p(
        f"Generated by tdcontrol {study['version']} (`tdcontrol reproduce`). The paper "
        "compares three time delay controllers with nonsingular terminal sliding modes on a "
        "two-link arm in three cases; this report puts the same runs next to its Figures 2 to "
        "7 and adds the numbers the paper does not print. Simulating the "
        f"{sum(len(e['document']['controllers']) for e in study['sets'])} runs took "
        f"{study['wall_time']:.1f} s."))
    if claims.get("shortened"):
        blocks.append(_p("**These runs were shortened** (`--duration "
                         f"{study['duration']:g}`): the numbers and verdicts below describe "
                         "the shortened runs, not the paper's set-up."))

    # Verdict overview.
    keys = [e["key"] for e in study["sets"]]
    blocks.append(_h(2, "Verdicts at a glance"))
    rows = []
    for claim in claims["claims"]:
        row = [f"({claim['id']}) {claim['text']}"]
        for key in keys:
            vd = claim["verdicts"].get(key)
            row.append("—" if vd is None else _VERDICT_MARK.get(vd["verdict"], vd["verdict"]))
        rows.append(row)
    blocks.append(_table(["claim", *keys], rows,
                         "— : the claim does not concern this case. The criteria and the "
                         "numbers are in the section on the claims."))
    blocks.append(_p("Why, in one line each:"))
    blocks.append(_ul(_reasons(claims)))

    # Set-up and assumptions.
    blocks += _setup_blocks(study)

    # Results per run set.
    blocks.append(_h(2, "Results per case"))
    blocks.append(_p(
        "Errors are shown in degrees here; `metrics.json` and `metrics.csv` hold the same "
        "values in radians. RMSE is over all samples of the run (t from 0), `RMSE t >= 1 s` "
        "leaves out the start-up transient, window columns are the RMSE in the paper's zoom "
        "windows. TV is the total variation of the torque, sum of |tau[k+1] - tau[k]|. "
        "Each cell gives joint 1 / joint 2. Computed torque is a model-based reference with an "
        "exact model; it is not in the paper and not in the figures."))
    for entry in study["sets"]:
        blocks += _set_blocks(entry, study["roles"])

    # Claims.
    blocks.append(_h(2, "The paper's claims, checked"))
    blocks.append(_p(
        "Each verdict is computed from this run's numbers with fixed criteria (below); nothing "
        "was tuned to make a claim hold. A claim **holds** when every part of it holds, "
        "**partly holds** when some part does, and **does not hold** when no part does."))
    thresholds = study["thresholds"]
    blocks += _claim1_blocks(claims["claims"][0], thresholds, study["paper_controllers"])
    blocks += _claim2_blocks(claims["claims"][1], thresholds)
    blocks += _claim3_blocks(claims["claims"][2], thresholds)

    robots = study.get("robots", ())
    if robots:
        blocks += _robot_section(robots)
    task_robots = study.get("task_robots", ())
    if task_robots:
        blocks += _task_space_section(task_robots)

    # Files.
    blocks.append(_h(2, "Files"))
    files = [
        "`report.md`, `report.html`: this report (the HTML embeds its figures).",
        "`claims.json`: the verdicts and every number behind them.",
        "`metrics.csv`: every metric of every run, one row per set x controller x metric "
        "(x window) x joint, columns set, case, noise_variant, controller, metric, window, "
        "joint, value, unit (SI units, angles in rad).",
        "`<set>/metrics.json`: `{case, label, settings, controllers: {name: metrics}, "
        "tdcontrol_version}`, one value per joint; `<set>/metrics.csv`: its rows.",
        "`<set>/<set>-overview.png`, `<set>/<set>-zoom.png`: the figures.",
        "`<set>/results/<controller>.npz`: each run, `tdcontrol.Result.load(path)` reads it.",
    ]
    if robots:
        files.append(
            "Robots: `<scenario>/` (" + ", ".join(f"`{e['name']}`" for e in robots) + ") with "
            "`metrics.json` (`tdcontrol.studies.documents.scenario_document`: windows 'before "
            "payload' "
            "and 'after payload', saturation_fraction), `metrics.csv`, "
            "`<scenario>-overview.png`, `<scenario>-zoom.png` (with a payload in the run) and "
            "`results/<controller>.npz`.")
    if task_robots:
        files.append(
            "Task space: `<scenario>/` (" + ", ".join(f"`{e['name']}`" for e in task_robots)
            + ") with `metrics.json` (Cartesian position RMSE [mm] per window), `metrics.csv`, "
            "`<scenario>-end-effector.png` and `results/<controller>.npz`.")
    blocks.append(_ul(files))
    title = "tdcontrol: reproduction of the paper's study"
    return blocks_to_markdown(blocks), blocks_to_html(blocks, title)


#: Per claim, its parts: (flag in the verdict, what is true when the part holds, what is
#: true when it fails). Each sentence states a fact, never a negated claim, so that it cannot
#: be read as its opposite.
_PARTS = {
    1: (("tracks_well", "all three of the paper's controllers track within the threshold",
         "not all three of the paper's controllers track within the threshold"),
        ("antsm_smallest", "ANTSM has the smallest errors among the paper's three in every "
                           "comparison",
         "ANTSM does not have the smallest errors among the paper's three in every "
         "comparison")),
    2: (("within_bounds", "K_hat stays within [K_min, K_max]", "K_hat leaves [K_min, K_max]"),
        ("rises_at_every_event", "K_hat rises at every start-up, reversal and corner",
         "K_hat misses a rise at some start-up, reversal or corner"),
        ("falls_back_after_every_rise", "K_hat falls back after every rise",
         "K_hat stays high after some rise")),
    3: (("torque_noisy", "the torque is noisy", "the torque is not noisy"),
        ("bounded", "the torque stays bounded", "the torque is not bounded"),
        ("no_chattering", "the torque does not chatter", "the torque chatters")),
}


def _reasons(claims) -> list[str]:
    """One line per claim and set: the verdict, then what is true ("met: ...") and what is
    not ("not met: ...")."""
    out = []
    for claim in claims["claims"]:
        for key, vd in claim["verdicts"].items():
            if vd["verdict"] == "not evaluated":
                out.append(f"Claim {claim['id']}, {key}: **not evaluated** "
                           f"({vd.get('reason', '')}).")
                continue
            met = [yes for flag, yes, _ in _PARTS[claim["id"]] if vd.get(flag)]
            unmet = [no for flag, _, no in _PARTS[claim["id"]] if not vd.get(flag)]
            line = f"Claim {claim['id']}, {key}: **{vd['verdict']}**."
            if met:
                line += " Met: " + "; ".join(met) + "."
            if unmet:
                line += " Not met: " + "; ".join(unmet) + "."
            if claim["id"] == 1:
                line += (f" ANTSM is smallest in {vd['wins']} of {vd['n_comparisons']} "
                         "comparisons with the other two of the paper.")
                beaten = [c for c, e in vd.get("extra_controllers", {}).items()
                          if not all(e["antsm_smaller"])]
                if beaten:
                    line += (" Beyond the paper, " + " and ".join(beaten)
                             + (" has" if len(beaten) == 1 else " have")
                             + " a smaller RMSE than ANTSM on some joint.")
            if claim["id"] == 2:
                line += (f" ({vd['rises']} of {vd['n_event_checks']} rises, "
                         f"{vd['falls_back']} fall-backs.)")
            out.append(line)
    return out


def _setup_blocks(study: Mapping) -> list:
    s = study["setup"]
    tdc = s["tdc"]
    sigma = math.sqrt(paper.NOISE_POWER / paper.NOISE_SAMPLE_TIME)
    blocks = [_h(2, "Set-up")]
    items = [
        f"Plant: the paper's {_arm_text()}; disturbance tau_d = sin(pi t) N m on both joints; "
        "start at rest at q = q_d(0) = 0.",
        f"Sample time T = {s['dt'] * 1e3:g} ms for the controller, torque held between samples "
        f"(zero-order hold). The plant is continuous: fixed-step RK4 with {s['substeps']} "
        f"substeps per sample ({s['dt'] / s['substeps'] * 1e3:g} ms), the disturbance "
        "evaluated at every RK4 stage.",
        f"Gains of the three sliding-mode controllers (section 4.2 of the paper): "
        f"{_gains_text()}, L = 1 ms; K_hat(0) = K_min. The proposed controller runs in the "
        "boundary-layer form of eq. (39), as in the paper's simulations.",
        "Classical TDC (eq. 6, not in the paper): "
        + (f"kp = {_pair(tdc['kp'])} s^-2, kd = {_pair(tdc['kd'])} s^-1 (joint 1 / joint 2)"
           if tdc else "not run")
        + ". The paper gives no gains for it; the defaults place both poles of the error "
        "dynamics at -10 rad/s (critically damped, kp = omega^2, kd = 2 omega), about the "
        "bandwidth of the sliding-mode laws near their surface and two decades below the "
        "1 kHz sample rate.",
        "Computed torque (extra reference): the exact model of the arm, PD outer loop with "
        "the same poles as classical TDC, friction feed-forward at the reference velocity.",
        f"Case 2 noise: band-limited white noise of power {paper.NOISE_POWER:g} sampled at "
        f"{paper.NOISE_SAMPLE_TIME * 1e3:g} ms, i.e. Gaussian with sigma = sqrt(P / Ts) = "
        f"{sigma:.3g} rad, a new draw per sample, seed {study['seed']}.",
        "Durations: cases 1 and 2 run 15 s, case 3 runs 16 s"
        + (f" (shortened here to at most {study['duration']:g} s)" if study["duration"]
           else "")
        + ". Zoom windows: " + "; ".join(
            f"case {c}: " + ", ".join(f"[{a:g}, {b:g}] s" for a, b in paper.WINDOWS[c])
            for c in paper.CASES) + ".",
    ]
    blocks.append(_ul(items))
    blocks.append(_h(2, "Assumptions and reproduction decisions"))
    blocks.append(_p("The paper leaves these open or prints them wrongly; the project decided "
                     "as follows, and every decision is a parameter of the code."))
    blocks.append(_ul([
        "Dynamics re-derived with Lagrange's method: the lumped dynamics are "
        "h = (M(q) - M_bar) qdd + C(q, qd) qd + G(q) + Fr(qd) + tau_d; the labels of eqs. (34) "
        "and (35) are swapped (the bracket with sin(q2) velocity products is C(q, qd) qd, the "
        "one with g cos terms is G(q)); the second row of C(q, qd) qd is "
        "+ l1 l2 m2 sin(q2) qd1^2, not qd2^2.",
        "sig(x)^p is |x|^p sgn(x) element-wise, with sgn(0) = 0.",
        "Adaptive law eq. (10) integrated by forward Euler and clamped to [K_min, K_max] "
        "(this differs from the literal piecewise law only at the bounds).",
        "Time delay estimation in discrete time with L = T: velocity and acceleration by "
        "backward differences of the measured position.",
        "Start-up: q(-1) = q(-2) = q(0) and tau(-1) = 0 (model-free: no gravity compensation "
        "at t = 0). This causes a start-up transient while the estimate builds up, which is why "
        "the paper's zoom windows start at t = 1 s.",
        "The plant is integrated by RK4 at 10 substeps per sample with the torque held (the "
        "paper does not say how it integrated).",
        "Case 2 noise placement, which the paper does not state: **variant A** (the headline, "
        "set `case2`) adds the noise to the measured position that forms the error e, velocity "
        "and acceleration coming from a clean sensor; **variant B** (the sensitivity run, set "
        "`case2-noiseB`) adds it to the measured position and lets it propagate through the "
        "finite differences, as on an encoder-only robot. With sigma = 3.16e-3 rad and T = "
        "1 ms, variant B differentiates the noise twice and drives the torque to the order of "
        "1000 N m.",
        "Case 3, for which the paper gives no formula: both joints follow straight lines "
        "through t = " + ", ".join(f"{x:g}" for x in paper.CASE3_TIMES) + " s and "
        + ", ".join(f"{x:g}" for x in paper.CASE3_DEGREES) + " degrees (15 deg/s, then "
        "30 deg/s after t = 8 s), 16 s. The reference acceleration is zero and the velocity "
        "jumps at the corners.",
        "Case 1 and 2 reference: one quintic per segment through the via points of Table 1 "
        "(t = 0, 3, 7, 11, 15 s; 0, 30, -30, 30, 0 degrees), at rest at every via point.",
        "Classical TDC's gains kp = 100 s^-2, kd = 20 s^-1 are the project's choice (see "
        "Set-up), not the paper's.",
    ]))
    return blocks


def _set_blocks(entry: Mapping, roles: Mapping) -> list:
    blocks = [_h(3, f"{entry['key']}: {entry['title']}")]
    if entry["shortened"]:
        blocks.append(_p(f"Shortened to {entry['duration']:g} s of "
                         f"{entry['full_duration']:g} s."))
    numbers = {1: (2, 3), 2: (4, 5), 3: (6, 7)}[entry["case"]]
    key = entry["key"]
    for kind, caption in (
            ("overview", f"{key}: tracking, TDE error h - h_hat, tracking error, torque and "
                         f"adaptive gain K_hat (compare with the paper's Figure {numbers[0]})."),
            ("zoom", f"{key}: tracking errors in the zoom windows (compare with the paper's "
                     f"Figure {numbers[1]}).")):
        fig = entry["figures"].get(kind)
        if fig:
            blocks.append(_fig(fig["path"], fig["png"], caption))
    if entry.get("charts"):
        # The figures' colours; imported here so that importing the report module does not
        # load matplotlib (the figures of the set are drawn by then anyway).
        from ..plotting import STYLE

        colors = {name: STYLE.get(name, {}).get("color", "#555")
                  for name in entry["charts"][0]["series"]}
        blocks.append(_charts(key, entry["charts"], colors))
    wins = [f"{a:g}-{b:g}" for a, b in entry["windows"]]
    recs = entry["document"]["controllers"]
    head = ["controller", "RMSE [deg]", "RMSE t >= 1 s [deg]", "max abs e [deg]"]
    head += [f"RMSE {w} s [deg]" for w in wins]
    rows = []
    for name, rec in recs.items():
        row = [f"{name} ({roles.get(name, '')})", _pair(rec["rmse"], _deg),
               _pair(rec["rmse_after_1s"], _deg), _pair(rec["max_abs_error"], _deg)]
        row += [_pair(rec["windows"][w], _deg) for w in wins]
        if rec["status"] != "ok":
            row[0] += f" — {rec['message']}"
        rows.append(row)
    blocks.append(_table(head, rows, "joint 1 / joint 2"))
    head = ["controller", "IAE [deg s]", "RMS torque [N m]", "torque TV [N m]",
            "max abs tau [N m]", "RMS of h - h_hat [N m]", "mean K_hat", "max K_hat"]
    rows = []
    for name, rec in recs.items():
        rows.append([name, _pair(rec["iae"], _deg), _pair(rec["rms_torque"]),
                     _pair(rec["tau_total_variation"]), _pair(entry["peaks"][name]),
                     _pair(rec["tde_error_rms"]), _pair(rec["K_hat_mean"]),
                     _pair(rec["K_hat_max"])])
    blocks.append(_table(head, rows, "joint 1 / joint 2; n/a: the controller has no TDE or no "
                                     "adaptive gain"))
    return blocks


def _claim1_blocks(claim, thr, paper_controllers) -> list:
    blocks = [_h(3, f"Claim 1: {claim['text']}")]
    blocks.append(_p(
        f"Criterion: the three controllers of the paper ({', '.join(paper_controllers)}) "
        f"**track well** when the RMSE over t >= 1 s is below {thr['track_well_deg']:g} deg "
        "on each joint (1.7 % of the 60 deg swing of the references); ANTSM has **the smallest "
        "errors** when its RMSE is below that of both other controllers on each joint, over "
        "the whole run and in each of the paper's zoom windows."))
    rows = []
    for key, vd in claim["verdicts"].items():
        if vd["verdict"] == "not evaluated":
            rows.append([key, vd["verdict"], vd.get("reason", ""), "", ""])
            continue
        rmse = "; ".join(f"{c} {_pair(vals)}" for c, vals in vd["rmse_deg"].items())
        losses = [f"{c['what']} j{c['joint']} ({c['best_other']} {_deg(c['best_other_value'])}"
                  f" < {_deg(c['antsm'])} deg)" for c in vd["comparisons"]
                  if not c["antsm_smallest"]]
        small = f"{vd['wins']} of {vd['n_comparisons']}"
        if losses:
            small += "; not smallest: " + ", ".join(losses)
        extra = []
        for c, e in vd["extra_controllers"].items():
            flags = e["antsm_smaller"]
            extra.append(f"{c}: RMSE {_pair(e['rmse'], _deg)} deg, ANTSM smaller on "
                         f"{sum(flags)} of {len(flags)} joints")
        rows.append([key, vd["verdict"],
                     ("yes" if vd["tracks_well"] else "no") + f" ({rmse} deg)",
                     ("yes" if vd["antsm_smallest"] else "no") + f" ({small})",
                     "; ".join(extra)])
    blocks.append(_table(["set", "verdict", "all three track well (RMSE t >= 1 s, j1 / j2)",
                          "ANTSM smallest (comparisons won)", "beyond the paper"], rows))
    return blocks


def _claim2_blocks(claim, thr) -> list:
    blocks = [_h(3, f"Claim 2: {claim['text']}")]
    blocks.append(_p(
        "Criterion, on ANTSM's K_hat per joint: the events are the start-up (t = 0) and every "
        "velocity reversal or corner of the reference. K_hat **rises** at an event when it "
        f"exceeds its value at the event within {thr['event_window']:g} s (and before the next "
        f"event); it **falls back** when, after that peak and before the next event, it gives "
        f"back at least {thr['fall_back_share']:.0%} of its rise above K_min; it stays "
        f"**within bounds** when every sample lies in [K_min, K_max] (tolerance "
        f"{thr['bound_tolerance']:g}). Also shown: the share of the run K_hat spends in the "
        "top tenth of its range, and how often an increase of K_hat coincides with "
        "|s| > Delta, the trigger of eq. (10) (a check of the law itself)."))
    rows = []
    for key, vd in claim["verdicts"].items():
        if vd["verdict"] == "not evaluated":
            rows.append([key, vd["verdict"], vd.get("reason", ""), "", "", ""])
            continue
        misses = []
        for ev in vd["events"]:
            for j in ev["joints"]:
                if not j["rises"]:
                    why = " (already at K_max)" if j["already_at_K_max"] else ""
                    misses.append(f"t = {ev['t']:g} s j{j['joint']}: no rise{why}")
                elif not j["falls_back"]:
                    misses.append(f"t = {ev['t']:g} s j{j['joint']}: stays at "
                                  f"{_num(j['lowest_after_peak'])} or above after peak "
                                  f"{_num(j['peak'])}")
        up = vd["increases_with_s_above_Delta"]
        rows.append([
            key, vd["verdict"],
            f"{vd['rises']} of {vd['n_event_checks']}",
            f"{vd['falls_back']} of {vd['rises']}",
            ("yes" if vd["within_bounds"] else "no")
            + f" (K_hat from {_pair(vd['K_hat_min'])} to {_pair(vd['K_hat_max'])}, bounds "
              f"[{_pair(vd['K_min'])}], [{_pair(vd['K_max'])}])",
            f"top tenth {_pair([100 * x for x in vd['share_of_time_in_top_tenth']])} % of the "
            f"time; increases with |s| > Delta: {'n/a' if up is None else f'{100 * up:.1f} %'}"
            + ("; " + "; ".join(misses[:6]) + ("; ..." if len(misses) > 6 else "")
               if misses else ""),
        ])
    blocks.append(_table(["set", "verdict", "rises at events (event x joint)",
                          "falls back after a rise", "within [K_min, K_max]", "details"], rows))
    return blocks


def _claim3_blocks(claim, thr) -> list:
    blocks = [_h(3, f"Claim 3: {claim['text']}")]
    blocks.append(_p(
        "Criterion, per controller and joint, against the same controller on the noise-free "
        "case 1: the torque's oscillation is measured by its total variation TV = sum of "
        "|tau[k+1] - tau[k]|. The torque is **noisy** when noise raises TV at least "
        f"{thr['noisy_factor']:g}-fold; it is **without chattering** when TV rises at most "
        f"{thr['chatter_factor']:g}-fold (noise that merely shows in the torque raises TV a "
        "few times; switching at the sample rate raises it by orders of magnitude); it is "
        f"**bounded** when the run stays finite and max |tau| is at most "
        f"{thr['bounded_factor']:g} times the noise-free max |tau|. The verdict is taken on "
        "the paper's three controllers; classical TDC is shown for comparison."))
    for key, vd in claim["verdicts"].items():
        if vd["verdict"] == "not evaluated":
            blocks.append(_p(f"{key}: not evaluated ({vd.get('reason', '')})."))
            continue
        blocks.append(_p(
            f"**{key}: {vd['verdict']}** — noisy: {'yes' if vd['torque_noisy'] else 'no'}, "
            f"bounded: {'yes' if vd['bounded'] else 'no'}, without chattering: "
            f"{'yes' if vd['no_chattering'] else 'no'}."))
        rows = []
        for name, c in vd["controllers"].items():
            rows.append([name + ("" if c["paper_controller"] else " (not judged)"),
                         _pair(c["max_abs_tau"]), _pair(c["max_abs_tau_noise_free"]),
                         _pair(c["peak_ratio"]), _pair(c["tv_ratio"]),
                         "yes" if c["noisy"] else "no", "yes" if c["bounded"] else "no",
                         "yes" if c["no_chattering"] else "no"])
        blocks.append(_table(["controller", "max abs tau [N m]", "noise-free [N m]",
                              "peak ratio", "TV ratio", "noisy", "bounded",
                              "without chattering"], rows, "joint 1 / joint 2"))
    return blocks


# -- robot scenarios --------------------------------------------------------------------------

def _law_gains(name: str) -> tuple:
    """The gains a table shows for controller ``name`` (none for a name it does not know)."""
    return registry.law_gains(name) if name in registry.NAMES else ()


def _joints(values, fn=_num) -> str:
    """A per-joint value: one number when every joint has the same, else ``j1 / j2 / ...``."""
    if not isinstance(values, list | tuple):
        return str(values) if isinstance(values, str | bool) else fn(values)
    if len(set(values)) == 1:
        return fn(values[0])
    return " / ".join(fn(x) for x in values)


# -- reading documents ------------------------------------------------------------------------

def rms_over_joints(values) -> float | None:
    """RMS over the joints of per-joint RMSEs (the RMSE of every joint's error together), or
    None when a joint has no value."""
    if values is None or not len(values) or any(x is None for x in values):
        return None
    return math.sqrt(sum(x * x for x in values) / len(values))


def rmse_columns(document: Mapping) -> list[tuple[str, str, list | None]]:
    """The RMSE windows a document ranks by: ``(label, key, span)`` for the whole run, after
    the start-up (``t >= 1 s``) and each named window (span ``[t0, t1]`` [s])."""
    windows = document["settings"].get("windows", {})
    columns = [("whole run", "rmse", None), ("t >= 1 s", "rmse_after_1s", None)]
    return columns + [(w, w, list(span)) for w, span in windows.items()]


def rmse_values(rec: Mapping, key: str, span) -> list | None:
    """A record's per-joint RMSE in one of :func:`rmse_columns` (None where it has none)."""
    return rec.get("windows", {}).get(key) if span is not None else rec.get(key)


def scenario_winners(document: Mapping) -> list[dict]:
    """Rank the controllers of a scenario's ``metrics.json`` document in each window.

    The measure is the RMSE over all joints together (the RMS of the per-joint RMSEs) [rad],
    over the whole run, after the start-up (``t >= 1 s``, when the run is longer) and in each
    metric window (``"before payload"``, ``"after payload"``). A controller without a value
    (a diverged run, a window it does not reach) is left out of that window's ranking.

    Returns:
        One entry per window: ``{"window": label, "span": [t0, t1] or None, "ranking":
        [[controller, rmse], ...] (best first), "winner", "runner_up" (or None),
        "ratio" (runner-up over winner, or None), "joints_won": {controller: joints where it
        has the smallest RMSE}, "n_joints", "left_out": [controllers without a value]}``.
    """
    recs = document["controllers"]
    out = []
    for label, key, span in rmse_columns(document):
        values = {c: rmse_values(rec, key, span) for c, rec in recs.items()}
        overall = {c: rms_over_joints(vals) for c, vals in values.items()}
        ranked = sorted((c for c, x in overall.items() if x is not None), key=overall.get)
        if not ranked:
            continue
        n = len(values[ranked[0]])
        won = dict.fromkeys(ranked, 0)
        for j in range(n):
            won[min(ranked, key=lambda c, j=j: values[c][j])] += 1
        best, second = ranked[0], ranked[1] if len(ranked) > 1 else None
        ratio = None
        if second is not None and overall[best] > 0.0:
            ratio = overall[second] / overall[best]
        out.append({"window": label, "span": span,
                    "ranking": [[c, overall[c]] for c in ranked], "winner": best,
                    "runner_up": second, "ratio": ratio, "joints_won": won, "n_joints": n,
                    "left_out": [c for c in recs if overall[c] is None]})
    return out


def _rmse_table_blocks(document: Mapping) -> list:
    """The RMSE per controller, per joint and over all joints [deg], for the whole run, after
    the start-up and in each window of a scenario's document, with the largest share of
    saturated samples: a caption and a table per window."""
    recs = document["controllers"]
    n = len(next(iter(recs.values()))["rmse"])
    blocks = []
    for label, key, span in rmse_columns(document):
        rows = []
        for c, rec in recs.items():
            vals = rmse_values(rec, key, span) or [None] * n
            deg = [None if x is None else math.degrees(x) for x in vals]
            total = rms_over_joints(deg)
            sat = max(rec.get("saturation_fraction") or [0.0])
            rows.append([c, *("-" if x is None else f"{x:.4f}" for x in deg),
                         "-" if total is None else f"{total:.4f}", f"{sat:.2%}"])
        blocks.append(_p(f"RMSE [deg], {label}:"))
        blocks.append(_table(["controller", *(f"J{j + 1}" for j in range(n)), "all",
                              "saturated"], rows))
    return blocks


def _scenario_items(document) -> list[str]:
    """The settings of a scenario's runs, one sentence each."""
    s = document["settings"]
    sc = s["scenario"]
    tde = s.get("tde")
    ctrls = s.get("controllers", {})
    limit = sc.get("torque_limit")
    n = len(limit) if limit else len(next(iter(document["controllers"].values()))["rmse"])
    traj = s.get("trajectory", {})
    items = [
        f"Plant: the {sc['robot']} model in MuJoCo ({n} joints), integrated by fixed-step RK4 "
        f"at {s['substeps']} substeps per control sample of T = {s['dt'] * 1e3:g} ms, the "
        "torque held between samples"
        + (f"; torque limits {_joints(limit)} N m (the plant clips the torque and every "
           "controller is told the limit)" if limit else "") + ".",
        f"Reference: quintic segments through {len(traj.get('times', []))} configurations at "
        f"t = {', '.join(f'{x:g}' for x in traj.get('times', []))} s, at rest at each; "
        f"simulated {s['duration']:g} s"
        + (f" of the scenario's {s.get('full_duration', s['duration']):g} s (shortened)"
           if s.get("shortened") else "") + ".",
    ]
    if sc.get("payload_mass", 0.0) > 0.0:
        text = (f"Payload: a {sc['payload_mass']:g} kg point mass at the flange from "
                f"t = {sc['payload_time']:g} s")
        if sc["payload_time"] >= s["duration"]:
            text += ", after the end of this run: the run has no payload phase"
        items.append(text + ".")
    else:
        items.append("No payload.")
    sigma = sc.get("noise_sigma")
    if sigma and (max(sigma) if isinstance(sigma, list) else sigma) > 0.0:
        where = {"A": "added to the position that forms e, derivatives from the clean signal",
                 "B": "added to the measured position and carried through the finite "
                      "differences"}.get(sc.get("noise_variant"), "")
        items.append(f"Position-measurement noise: Gaussian, sigma = {_joints(sigma)} rad, "
                     f"variant {sc.get('noise_variant')} ({where}), seed {s.get('seed')}.")
    else:
        items.append("No measurement noise.")
    items.append(
        f"Added friction (on top of the model's): viscous Fv = {_joints(sc['Fv'])} N m s/rad, "
        f"Coulomb Fc = {_joints(sc['Fc'])} N m; disturbance tau_d = A sin(2 pi f t + phase) "
        f"with A = {_joints(sc['disturbance_amplitude'])} N m, "
        f"f = {_joints(sc['disturbance_frequency'])} Hz.")
    items.append(f"Gain rule: the paper's sliding-mode gains rescaled with the error scale "
                 f"eps = {sc['error_scale']:g} and the time scale T_s = {sc['time_scale']:g} "
                 "(`tdcontrol.cases.scenarios`).")
    for name, params in ctrls.items():
        keys = [k for k in _law_gains(name) if k in params]
        text = f"`{name}`: " + ", ".join(f"{k} = {_joints(params[k])}" for k in keys)
        if name == "computed-torque":
            text += (f"; nominal model {params.get('model', '')} (mass scale "
                     f"{sc.get('mass_scale', 1.0):g}, friction scale "
                     f"{_joints(sc.get('friction_scale', 1.0))}): it knows neither the "
                     "disturbance nor the payload")
        items.append(text + ".")
    if tde:
        source = tde.get("source")
        if source == "suggest_M_bar":
            source = "`suggest_M_bar` on the nominal model"
        text = (f"M_bar = diag({', '.join(_num(x, 3) for x in tde['M_bar'])}) kg m^2 "
                f"({source}); TDE condition max_q ||I - M(q)^-1 M_bar||_2 = "
                f"{tde['condition']:.4f} without the payload")
        if tde.get("condition_with_payload") is not None:
            text += f", {tde['condition_with_payload']:.4f} with it"
        text += (f", on configurations sampled in the box the via points span plus "
                 f"{tde.get('bounds_margin', 0):g} rad")
        if tde.get("source") == "suggest_M_bar" and not tde.get("suggestion_ok", True):
            text += (f"; no diagonal brings the highest sampled-loop pole to the target "
                     f"{tde['suggestion_target']:.3g} there, so this is the best one "
                     f"({tde['suggestion_best']:.4f})")
        items.append(text + ".")
    return items


_WINDOW_TEXT = {"whole run": "Over the whole run", "t >= 1 s": "After the start-up (t >= 1 s)",
                "before payload": "Before the payload", "after payload": "After the payload"}


def _winner_sentences(winners) -> list[str]:
    """One sentence per window naming the controller with the smallest RMSE, from the
    numbers of :func:`scenario_winners`."""
    out = []
    for w in winners:
        head = _WINDOW_TEXT.get(w["window"], f"In the window {w['window']!r}")
        if w["span"]:
            head += f" ({w['span'][0]:g}-{w['span'][1]:g} s)"
        ranking = dict(w["ranking"])
        best = w["winner"]
        text = (f"{head}: **{best}** has the smallest RMSE over all joints, "
                f"{math.degrees(ranking[best]):.4g} deg")
        if w["runner_up"] is not None:
            runner = w["runner_up"]
            text += (f", {w['ratio']:.3g} times below the runner-up {runner} "
                     f"({math.degrees(ranking[runner]):.4g} deg)" if w["ratio"] else
                     f", as does {runner}")
        text += f"; it is best on {w['joints_won'][best]} of {w['n_joints']} joints"
        rest = [f"{c} on {k}" for c, k in w["joints_won"].items() if k and c != best]
        if rest:
            text += f" ({', '.join(rest)})"
        names = [c for c, _ in w["ranking"]]
        if best != "antsm" and "antsm" in names:
            text += (f"; the proposed antsm ranks {names.index('antsm') + 1} of {len(names)} "
                     f"({math.degrees(ranking['antsm']):.4g} deg)")
        if w["left_out"]:
            text += f"; no value for {', '.join(w['left_out'])}"
        out.append(text + ".")
    return out


def _peak_table(entry: Mapping) -> tuple:
    """Peak torque per joint and controller as a share of the torque limit."""
    limit = entry["torque_limit"]
    peaks = entry["peaks"]
    n = len(next(iter(peaks.values())))
    header = ["controller"] + [f"J{j + 1}" for j in range(n)]
    rows = []
    for name, peak in peaks.items():
        if limit:
            rows.append([name] + [f"{p:.3g} ({p / lim:.0%})" for p, lim in
                                  zip(peak, limit, strict=True)])
        else:
            rows.append([name] + [f"{p:.3g}" for p in peak])
    if limit:
        rows.append(["limit"] + [f"{x:g}" for x in limit])
    return header, rows


def _scenario_figures(entry: Mapping, key: str) -> list:
    blocks = []
    for kind, caption in (
            ("overview", f"{key}: per joint the tracking error, the torque with its limit, the "
                         "TDE error h - h_hat and the adaptive gain K_hat; the dotted line marks "
                         "the payload."),
            ("zoom", f"{key}: tracking errors before, around and after the payload.")):
        fig = entry["figures"].get(kind)
        if fig:
            blocks.append(_fig(fig["path"], fig["png"], caption))
    return blocks


def _scenario_blocks(entry: Mapping, level: int = 3, key: str | None = None) -> list:
    document = entry["document"]
    key = key or entry["name"]
    blocks = [_h(level, f"{entry['name']}: {entry['title']}")]
    if entry["shortened"]:
        blocks.append(_p(f"**Shortened** to {entry['duration']:g} s of "
                         f"{entry['full_duration']:g} s: the numbers describe the shortened "
                         "runs."))
    blocks.append(_p("Settings (per-joint values read joint 1 / joint 2 / ...; a single value "
                     "holds for every joint):"))
    blocks.append(_ul(_scenario_items(document)))
    winners = scenario_winners(document)
    if len(document["controllers"]) > 1 and winners:
        blocks.append(_p("Which controller tracks best, from the RMSE over all joints (the RMS "
                         "of the per-joint RMSEs) in each window:"))
        blocks.append(_ul(_winner_sentences(winners)))
    blocks += _scenario_figures(entry, key)
    blocks.append(_p("Errors in degrees; `all` is the RMS over the joints of the per-joint "
                     "RMSE; `saturated` is the largest share of samples at which a joint's "
                     "torque sat at its limit (`metrics.json` holds the values in radians)."))
    blocks += _rmse_table_blocks(document)
    header, rows = _peak_table(entry)
    blocks.append(_p("Peak torque |tau| [N m] per joint, as a share of the limit:"))
    blocks.append(_table(header, rows))
    return blocks


def _robot_section(robots) -> list:
    blocks = [_h(2, "Robots")]
    blocks.append(_p(
        "Beyond the paper: the same controllers on MuJoCo models of real arms, the scenarios "
        "of `tdcontrol.cases.scenarios`. The sliding-mode gains keep the paper's dimensionless "
        "structure, rescaled to each arm; M_bar is a constant diagonal chosen on the nominal "
        "model; computed torque uses the nominal model. The figures show the TDC family, as "
        "for the paper's cases; computed torque is in the tables. Simulating the "
        f"{sum(len(e['document']['controllers']) for e in robots)} robot runs took "
        f"{sum(e['wall_time'] for e in robots):.1f} s."))
    for entry in robots:
        blocks += _scenario_blocks(entry)
    return blocks


#: What each controller of a task-space scenario stands for.
_TASK_ROLES = {"antsm": "proposed, eq. 39, in task space", "cntsm": "Controller 2, eq. 37, "
               "in task space", "ntsm": "Controller 3, eq. 38, in task space",
               "tdc": "classical TDC, eq. 6, in task space",
               "antsm-joint": "ANTSM in joint space, through inverse kinematics",
               "computed-torque": "operational-space computed torque, nominal model"}


def _task_space_section(entries) -> list:
    """The task-space scenarios: the end effector's position RMSE [mm] and figure. Each entry:
    ``name``, ``document`` (:func:`tdcontrol.studies.task_space.task_scenario_document`) and
    ``figure`` (``{"path", "png"}`` or None)."""
    blocks = [_h(2, "Robots in task space")]
    blocks.append(_p(
        "The same laws on the end-effector error (`tdcontrol.cases.task_space`): the sliding "
        "surface and reaching law act on x_d - x, the TDE stays in joint space, the task "
        "acceleration is resolved by damped least squares with a nullspace posture task. "
        "Errors are the Euclidean distance |x_d - x| in mm."))
    for entry in entries:
        doc = entry["document"]
        blocks.append(_h(3, f"{entry['name']}: {doc['title']}"))
        labels = list(doc["windows"])
        rows = []
        for name, rec in doc["controllers"].items():
            rows.append([name, _TASK_ROLES.get(name, ""),
                         *(_num(rec["position_rmse_mm"][w], 4) for w in labels),
                         _num(rec["position_rmse_mm_whole_run"], 4), rec["status"]])
        blocks.append(_table(["controller", "role", *(f"{w} [mm]" for w in labels),
                              "whole run [mm]", "status"], rows))
        fig = entry.get("figure")
        if fig:
            blocks.append(_fig(fig["path"], fig["png"],
                               f"{entry['name']}: the end effector against its reference, the "
                               "distance |x_d - x| (log scale) and the path."))
    return blocks


def render_scenario_run(entry: Mapping, out, *, command: str = "", version: str = "",
                        key: str | None = None) -> tuple[str, str]:
    """The Markdown and HTML report of a single robot-scenario run (``tdcontrol run
    --robot``).

    Args:
        entry: the written scenario set as plain data
            (:func:`tdcontrol.studies.reproduce.report_entry`).
        out: the output directory (figure links in the entry are relative to it).
        command: the command line that made the run, quoted in the report.
        version: the tdcontrol version that made it.
        key: the figures' file name prefix.

    Returns:
        ``(markdown, html)``.
    """
    records = entry["document"]["controllers"]
    title = f"tdcontrol run: {entry['name']} with {', '.join(records)}"
    blocks = [_h(1, title)]
    blocks.append(_p(f"Generated by tdcontrol {version}"
                     + (f" (`{command}`)" if command else "") + ". Simulating took "
                     f"{entry['wall_time']:.1f} s."))
    for name, rec in records.items():
        if rec["status"] != "ok":
            blocks.append(_p(f"**{name} diverged**: {rec['message']}"))
    blocks += _scenario_blocks(entry, level=2, key=key)
    key = key or entry["name"]
    blocks.append(_h(2, "Files"))
    blocks.append(_ul([
        "`report.md`, `report.html`: this report (the HTML embeds its figures).",
        "`metrics.json`: `{scenario, label, case, title, settings, controllers: {name: "
        "metrics}, tdcontrol_version}`, one value per joint, in SI units (angles in rad); "
        "`metrics.csv`: the same values, one row per controller x metric (x window) x joint.",
        f"`{key}-overview.png`"
        + (f", `{key}-zoom.png`" if entry["figures"].get("zoom") else "")
        + ": the figures.",
        "`results/<controller>.npz`: each run, `tdcontrol.Result.load(path)` reads it.",
    ]))
    return blocks_to_markdown(blocks), blocks_to_html(blocks, title)
