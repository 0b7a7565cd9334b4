"""report.html: one self-contained page of a build (no network: plotly.js, from the plotly
package, is inlined), and the pages of `linkfab check --html` and `linkfab layers --html`.

A build's page shows, along one scrubber over the samples (at most 360 frames):
- the motion: the 2D animation of `linkfab animate` (its page, `present.animate`, inlined
  as a frame whose own scrubber the page drives);
- the 3D layered assembly moving through the cycle (plotly mesh3d, rotatable): parts,
  pins, bolt heads and nuts, each mesh once and per frame a rigid transform a part
  (`present.assembly3d`);
- per sample the least clearance between parts (and which pair), over every pair and
  over the pairs not joined at a pin, and the margin 1 − |t| from lock-up (or that the
  3D check was skipped, --no-check);
- the layer stack as a side view (`present.stack`), the sheets (their SVGs inline) or
  print plates, the BOM (bom.csv) and what was verified, in the words of `linkfab build`.

A page of a failing design shows the failing pose with the named parts in red: the 3D
view of the first collision (`check --html`) or the footprints where the first layering
rule breaks (`layers --html`, the figure of `layers --plot`).
"""

from __future__ import annotations

import base64
import csv
import io
import json
import math
import re
import tempfile
from collections.abc import Sequence
from html import escape
from pathlib import Path
from typing import Any

import numpy as np

from linkfab.fabrication import export
from linkfab.kinematics.motion import Motion, closing_step
from linkfab.model.design import Linkage
from linkfab.present import animate, assembly3d, stack

MAX_FRAMES = 360
"""Frames of a build's page: the design's samples, at most this many (spread evenly)."""


# -- what was verified ------------------------------------------------------------------------


def verified_line(cycle: dict, layering: Any, interference: Any,
                  printed: dict | None = None) -> str:
    """One line of what a build proved before writing (the words `linkfab build` prints).

    Args:
        cycle: report.json's "cycle". layering: the Layering. interference: the
            InterferenceReport, or None when the check was skipped (--no-check).
        printed: report.json's "print_in_place" when pins are printed with the parts
            (their caps are then no bought heads; the least clearances at them are said).
    """
    mm = cycle.get("min_margin")
    parts = ["cycle complete"]
    if mm:
        parts[0] += f" (min margin {mm['value']:.3f} at sample {mm['sample']}, joint {mm['joint']})"
    parts.append(f"{layering.count} layers ({layering.proof})")
    rep = interference
    if rep is None:
        parts.append("3D check skipped (--no-check)")
    else:
        tight = rep.tightest(1)
        gap = (f", least clearance {tight[0].clearance:.3f} mm ({tight[0].a} / {tight[0].b})"
               if tight else "")
        hw = sum(1 for n in rep.parts if n.startswith(("head-", "nut-")))
        kit = "printed pin caps" if printed else "bolt heads and nuts"
        what = f" ({len(rep.parts) - hw} parts and {hw} {kit})" if hw else ""
        parts.append(f"no collisions{what} over {len(rep.samples)} poses{gap}")
        if printed and printed.get("radial") is not None:
            parts.append(f"printed pins clear by {printed['radial']:.3f} mm radially and "
                         f"{printed['vertical']:.3f} mm under their caps (nominal "
                         f"{printed['nominal']['radial']:g} and {printed['nominal']['vertical']:g})")
    return "verified: " + "; ".join(parts)


# -- frames ------------------------------------------------------------------------------------


def frame_samples(lk: Linkage, n: int, frames: int) -> np.ndarray:
    """The motion sample shown at each of `frames` frames of the animation of a design of
    `n` samples (`animate.frame_angles` resamples the cycle the same way), shape (frames,)."""
    if frames == n:
        return np.arange(n)
    k = np.arange(frames)
    if lk.motion.angles is None or closing_step(lk, lk.motion.phi(), False) is not None:
        return np.round(k * n / frames).astype(int) % n
    return np.round(k * (n - 1) / max(frames - 1, 1)).astype(int)


def _margins(m: Motion, samples: np.ndarray) -> dict:
    """Margin 1 − |t| and its joint at each sample of `samples`."""
    values = np.asarray(m.margin, float)[samples]
    if m.triangle_joints:
        tri = np.asarray(m.triangle_margins)[samples]
        joints = [m.triangle_joints[int(t)] for t in np.nanargmin(tri, axis=1)]
    else:
        joints = [""] * len(samples)
    return {"values": [None if not math.isfinite(v) else round(float(v), 6) for v in values],
            "joints": joints}


# -- the build's page --------------------------------------------------------------------------


def build_scene(res: Any) -> animate.Scene:
    """The animation scene of a build's page and preview: the design's samples, at most
    MAX_FRAMES frames, coloured by the build's layering."""
    return animate.scene(res.linkage, frames=min(res.motion.samples, MAX_FRAMES),
                         layering=res.layering)


def build_page(res: Any, report: dict, folder: Path, sc: animate.Scene) -> str:
    """The HTML of a build's report.html.

    Args:
        res: the `BuildResult` being written. report: the content of its report.json
            (without files and timings). folder: the folder the build's files are being
            written in (its sheets and bom.csv are read from there). sc: `build_scene(res)`.
    """
    lk, m, ps, rep = res.linkage, res.motion, res.parts, res.interference
    n = m.samples
    frames = sc.frames
    samples = frame_samples(lk, n, frames)
    parts = list(ps) + list(ps.fasteners())
    part_meshes = assembly3d.meshes(parts)
    poses = assembly3d.transforms(lk, parts, np.asarray(m.positions)[samples])
    verified = verified_line(report["cycle"], res.layering, rep, report.get("print_in_place"))
    data: dict[str, Any] = {
        "name": lk.name,
        "mode": "build",
        "fps": animate.DEFAULT_FPS,
        "frames": [{"sample": int(s), "angle": round(math.degrees(float(m.angles[s])), 4)}
                   for s in samples],
        "samples": n,
        "margin": _margins(m, samples),
        "margin_min": report["cycle"].get("min_margin"),
        "clearance": None,
        "checked": rep is not None,
        **assembly3d.scene_data(parts, part_meshes, poses),
    }
    if rep is not None:
        cl = assembly3d.clearance(rep, parts, part_meshes, poses)
        data["clearance"] = {
            "pairs": [list(ab) for ab in cl.pairs],
            "least": [round(float(v), 6) for v in cl.least],
            "which": cl.which.tolist(),
            "free": [None if not math.isfinite(v) else round(float(v), 6) for v in cl.free],
            "free_which": cl.free_which.tolist(),
            "report_min": report["interference"]["min_clearance"],
        }
    inter = report["interference"]
    if rep is None:
        check_text = ("The 3D interference check was skipped (--no-check): no clearances "
                      "between parts are known for this build.")
    else:
        mc = inter["min_clearance"]
        check_text = (f"3D check: {inter['pairs_tested']} pairs × {inter['poses']} poses, "
                      f"no collisions; least clearance {mc['clearance']:.6g} mm "
                      f"({mc['a']} / {mc['b']}, sample {mc['sample']}), certified ≥ "
                      f"{mc['bound']:.6g} mm over every pose; resolution "
                      f"{inter['settings']['resolution']:g} mm.")
    sv = stack.stack_view(report["layering"], ps.fasteners(), ps.spacers)
    body = [
        _header(lk, verified, report),
        _player(sc, frames),
        (f'<section><h2>Clearance and margin per sample</h2><p id="lf-check">'
        f"{escape(check_text)}</p>"
        '<div id="lf-plot" class="plot"></div></section>'),
        (f'<section><h2>Layer stack</h2>{stack.to_svg(sv)}'
        f"<p>{escape(report['layering']['proof'])}; {report['layering']['count']} layers, "
        f"total pin span {report['layering']['span']} layers.</p></section>"),
        _sheets(lk, res.sheets, ps, folder, report),
        _bom(folder / "bom.csv"),
        _verified_section(verified, report),
    ]
    return _page(f"{lk.name}: linkfab build report", "\n".join(body), data)


def _header(lk: Linkage, verified: str, report: dict) -> str:
    d = report["design"]
    s = report["settings"]
    return (f"<header><h1>{escape(lk.name)}</h1><p>{escape(str(d['source']))} "
            f"(sha256 {escape(str(d['sha256'])[:12])}…): {d['joints']} joints, "
            f"{d['components']} components; {escape(s['process'])}, {s['thickness']:g} mm "
            f"{escape(str(s['material']))}, linkfab {escape(report['linkfab'])}</p>"
            f'<p id="lf-verified" class="verified">{escape(verified)}</p></header>')


def _animation_page(sc: animate.Scene) -> str:
    """The page `linkfab animate` writes for scene `sc`."""
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "motion.html"
        animate.write_html(sc, p)
        return p.read_text(encoding="utf-8")


def _player(sc: animate.Scene, frames: int) -> str:
    w, h = sc.size
    return (
        '<section><h2>Motion</h2>'
        '<div id="lf-controls"><button id="lf-play" type="button">play</button>'
        f'<input id="lf-scrub" type="range" min="0" max="{frames - 1}" value="0" step="1">'
        '<span id="lf-count"></span></div>'
        '<p id="lf-readout"></p>'
        '<div class="views">'
        f'<iframe id="lf-anim" title="2D motion" width="{w + 30}" height="{h + 24}" '
        f'srcdoc="{escape(_animation_page(sc), quote=True)}"></iframe>'
        '<div id="lf-3d" class="view3d"></div></div>'
        f'<p class="note">Left: the parts as cut, {escape(sc.note)}. Right: the layered '
        "assembly in 3D (drag to turn it, scroll to zoom): parts "
        "coloured by layer, pins light grey, bolt heads dark grey, nuts mid grey.</p>"
        "</section>"
    )


def _svg_inline(text: str, prefix: str) -> str:
    """An SVG file's text as an inline element, its ids prefixed (unique in the page)."""
    text = re.sub(r"<\?xml[^>]*\?>\s*", "", text)
    text = re.sub(r'\bid="([^"]*)"', lambda mo: f'id="{prefix}-{mo.group(1)}"', text)
    return re.sub(r'<svg\b', '<svg class="sheet"', text, count=1)


def _sheets(lk: Linkage, sheets: Sequence[Any], ps: Any, folder: Path, report: dict) -> str:

    out = []
    if lk.fabrication.process == "laser":
        title = "Laser sheets"
        for sh in sheets:
            svg = (folder / "sheets" / f"sheet-{sh.index}.svg").read_text(encoding="utf-8")
            out.append(f"<figure><figcaption>sheets/sheet-{sh.index}.svg ({sh.size[0]:g} × "
                       f"{sh.size[1]:g} mm): {len(sh.placements)} parts</figcaption>"
                       f"{_svg_inline(svg, f'sheet{sh.index}')}</figure>")
    else:
        title = "Print plates"
        with tempfile.TemporaryDirectory() as tmp:
            for sh in sheets:  # the plate's layout drawn as a sheet would be
                p = Path(tmp) / f"plate-{sh.index}.svg"
                export.write_svg(sh, export.sheet_labels(sh, ps), p)
                out.append(f"<figure><figcaption>print/plate-{sh.index}.stl ({sh.size[0]:g} × "
                           f"{sh.size[1]:g} mm bed): {len(sh.placements)} parts</figcaption>"
                           f"{_svg_inline(p.read_text(encoding='utf-8'), f'plate{sh.index}')}"
                           "</figure>")
    return f'<section id="lf-sheets"><h2>{title}</h2>{"".join(out)}</section>'


def _bom(path: Path) -> str:
    rows = list(csv.reader(io.StringIO(path.read_text(encoding="utf-8"))))
    head = "".join(f"<th>{escape(c)}</th>" for c in rows[0])
    body = "".join("<tr>" + "".join(f"<td>{escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows[1:])
    return (f'<section><h2>Bill of materials (bom.csv)</h2><table id="lf-bom"><thead><tr>'
            f"{head}</tr></thead><tbody>{body}</tbody></table></section>")


def _verified_section(verified: str, report: dict) -> str:
    lay, cyc, inter = report["layering"], report["cycle"], report["interference"]
    items = [f"the motion cycle completes over {cyc['samples']} samples"]
    if cyc.get("min_margin"):
        mm = cyc["min_margin"]
        items[0] += (f"; least margin 1 − |t| {mm['value']:.4f} at sample {mm['sample']} "
                     f"(joint {mm['joint']}), at least {cyc['min_margin_required']:g} required")
    items.append(f"{lay['count']} layers: {lay['proof']}")
    if inter.get("checked"):
        items.append(f"no two of {len(inter['parts'])} parts collide at any of "
                     f"{inter['poses']} poses ({inter['pairs_tested']} pairs, "
                     f"{inter['exact_tests']} exact manifold3d tests)")
    else:
        items.append("3D interference check skipped (--no-check)")
    li = "".join(f"<li>{escape(t)}</li>" for t in items)
    return (f'<section><h2>Verified</h2><p class="verified">{escape(verified)}</p><ul>{li}</ul>'
            "<p>The same words as <code>linkfab build</code> and report.json.</p></section>")


# -- pages of a failing (or passing) check ------------------------------------------------------


def check_page(lk: Linkage, motion: Motion, report: Any, parts: Sequence[Any]) -> str:
    """The page of `linkfab check --html`: the 3D assembly at the pose of the first
    collision with the colliding parts in red (or, when nothing collides, at the pose of
    the least clearance with that pair in red), and the check's summary.

    Args:
        motion: the motion checked. report: its InterferenceReport. parts: the checked
            parts with their hardware, in the report's order.
    """
    first = report.first
    if first is not None:
        sample = first.sample
        hot = sorted({n for c in report.collisions if c.sample == sample for n in (c.a, c.b)})
        what = f"COLLISION at sample {sample}: {first.text()}"
    else:
        tight = report.tightest(1)
        sample = tight[0].sample if tight else 0
        hot = [tight[0].a, tight[0].b] if tight else []
        what = (f"no collisions; least clearance {tight[0].clearance:.4f} mm "
                f"({tight[0].a} / {tight[0].b}) at sample {sample}" if tight else "no collisions")
    part_meshes = assembly3d.meshes(parts)
    poses = assembly3d.transforms(lk, parts, np.asarray(motion.positions)[[sample]])
    data = {"name": lk.name, "mode": "pose", "hot": hot,
            **assembly3d.scene_data(parts, part_meshes, poses, hot=hot)}
    rows = "".join(f"<tr><td>{escape(c.a)}</td><td>{escape(c.b)}</td><td>{c.sample}</td>"
                   f"<td>{c.angle:.2f}</td><td>{c.kind}</td><td>{c.volume:.4g}</td></tr>"
                   for c in report.collisions[:200])
    table = ("<table id='lf-collisions'><thead><tr><th>a</th><th>b</th><th>sample</th>"
             f"<th>φ (°)</th><th>kind</th><th>volume (mm³)</th></tr></thead><tbody>{rows}"
             "</tbody></table>") if rows else ""
    angle = math.degrees(float(motion.angles[sample]))
    body = (f"<header><h1>{escape(lk.name)}: linkfab check</h1>"
            f'<p id="lf-verdict" class="{"bad" if first else "verified"}">{escape(what)}</p>'
            f"<p>Shown at sample {sample} (motor angle {angle:.2f}°); in red: "
            f'<span id="lf-hot">{escape(", ".join(hot))}</span>.</p></header>'
            '<section><div id="lf-3d" class="view3d wide"></div></section>'
            f"<section><h2>Summary</h2><pre>{escape(report.summary())}</pre>{table}</section>")
    return _page(f"{lk.name}: linkfab check", body, data)


def layers_page(lk: Linkage, motion: Motion, layering: Any = None, error: Any = None) -> str:
    """The page of `linkfab layers --html`: for a design with no stack (`error`, a
    LayeringError), the footprints at the pose where the first rule breaks with the
    parts that meet in red (the figure of `layers --plot`, as SVG: the culprits' elements
    have ids "conflict:<part>"); else the stack's side view and the footprints at the
    sample of least clearance."""
    from linkfab.present import figures

    if error is not None:
        buf = io.StringIO()
        figures.no_stack_figure(lk, motion, error).savefig(buf, format="svg")
        svg = re.sub(r"<\?xml[^>]*\?>\s*|<!DOCTYPE[^>]*>\s*", "", buf.getvalue())
        body = (f"<header><h1>{escape(lk.name)}: linkfab layers</h1>"
                f'<p id="lf-verdict" class="bad">{escape(str(error))}</p></header>'
                f'<section id="lf-failing">{svg}</section>')
        return _page(f"{lk.name}: no collision-free stack", body, None)
    buf = io.BytesIO()
    figures.plot_layers(lk, motion.positions, layering, buf)
    png = base64.b64encode(buf.getvalue()).decode("ascii")
    sv = stack.stack_view(layering.to_dict())
    body = (f"<header><h1>{escape(lk.name)}: linkfab layers</h1>"
            f'<pre id="lf-verdict">{escape(layering.summary())}</pre></header>'
            f"<section><h2>Layer stack</h2>{stack.to_svg(sv)}</section>"
            f'<section><h2>Footprints at the sample of least clearance</h2><img alt="footprints" '
            f'src="data:image/png;base64,{png}"></section>')
    return _page(f"{lk.name}: layer stack", body, None)


# -- the page ----------------------------------------------------------------------------------


def _plotly_js() -> str:
    """plotly.js as the plotly package ships it (never fetched)."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs().replace("</script", "<\\/script")


def _page(title: str, body: str, data: dict | None) -> str:
    """The whole page: style, body, plotly.js and the glue script when there is data."""
    scripts = ""
    if data is not None:
        js = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
        scripts = (f'<script type="application/json" id="lf-data">{js}</script>\n'
                   f"<script>{_plotly_js()}</script>\n<script>{_GLUE}</script>")
    return (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            f"<title>{escape(title)}</title><style>{_CSS}</style></head><body>\n{body}\n"
            f"{scripts}\n</body></html>\n")


_CSS = """
body{font-family:sans-serif;margin:16px;color:#111;max-width:1400px}
h1{font-size:22px;margin:4px 0}h2{font-size:17px;margin:18px 0 6px}
.verified{color:#075e07;font-weight:bold}.bad{color:#b00000;font-weight:bold}
#lf-controls{display:flex;gap:8px;align-items:center;max-width:1300px}
#lf-scrub{flex:1}#lf-readout{font-family:monospace;font-size:13px;min-height:2.6em}
.views{display:flex;flex-wrap:wrap;gap:8px;align-items:flex-start}
iframe{border:1px solid #ccc}
.view3d{flex:1 1 420px;min-width:420px;height:504px;border:1px solid #ccc}
.view3d.wide{width:100%;height:640px}
.plot{width:100%;max-width:1300px;height:420px}
.note{color:#444;font-size:13px}
svg.sheet{max-width:100%;height:auto;border:1px solid #ccc;background:#fff}
figure{margin:8px 0}
table{border-collapse:collapse;font-size:13px}td,th{border:1px solid #bbb;padding:2px 6px}
th{background:#eee}
"""

_GLUE = r"""
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("lf-data").textContent);
  var gd3 = document.getElementById("lf-3d");
  var hot = D.hot || [];
  var traces = D.bodies.map(function (b) {
    return {type: "mesh3d", name: b.name, x: b.x, y: b.y, z: b.z, i: b.i, j: b.j, k: b.k,
      color: b.colour, flatshading: true, opacity: (hot.length && !b.hot) ? 0.3 : 1,
      hovertemplate: b.name + "<extra></extra>", showscale: false,
      lighting: {ambient: 0.55, diffuse: 0.75, specular: 0.15, roughness: 0.6}};
  });
  function placed(p) {
    var T = D.poses[p], xs = [], ys = [];
    D.bodies.forEach(function (b, n) {
      var c = T[4 * n], s = T[4 * n + 1], tx = T[4 * n + 2], ty = T[4 * n + 3];
      var X = new Array(b.x.length), Y = new Array(b.x.length);
      for (var v = 0; v < b.x.length; v++) {
        X[v] = c * b.x[v] - s * b.y[v] + tx;
        Y[v] = s * b.x[v] + c * b.y[v] + ty;
      }
      xs.push(X); ys.push(Y);
    });
    return [xs, ys];
  }
  var first = placed(0);
  traces.forEach(function (t, n) { t.x = first[0][n]; t.y = first[1][n]; });
  var axis = {title: {text: ""}, showbackground: false};
  Plotly.newPlot(gd3, traces, {
    margin: {l: 0, r: 0, t: 0, b: 0}, showlegend: false, uirevision: "keep",
    scene: {aspectmode: "data", camera: {eye: {x: 0.9, y: -2.0, z: 1.5}},
      xaxis: axis, yaxis: axis, zaxis: axis}
  }, {displaylogo: false, responsive: true});
  window.linkfabReport = {data: D};
  if (D.mode !== "build") return;

  var N = D.frames.length;
  var scrub = document.getElementById("lf-scrub"), play = document.getElementById("lf-play");
  var count = document.getElementById("lf-count"), readout = document.getElementById("lf-readout");
  var anim = document.getElementById("lf-anim"), animScrub = null;
  var frame = 0, shown3d = -1, pending = false;

  function hook() {
    var doc = anim.contentDocument;
    if (!doc || !doc.getElementById("scrub")) return;
    animScrub = doc.getElementById("scrub");
    var bar = doc.getElementById("bar"), own = doc.getElementById("play");
    if (own && own.textContent === "pause") own.click();  // this page drives it
    if (bar) bar.style.display = "none";
    draw2d();
  }
  function draw2d() {
    if (!animScrub) return;
    animScrub.value = frame;
    animScrub.dispatchEvent(new anim.contentWindow.Event("input"));
  }
  anim.addEventListener("load", hook);
  hook();

  var x = D.frames.map(function (f) { return f.sample; });
  var plotted = [], C = D.clearance;
  function names(which) {
    return which.map(function (k) { return k < 0 ? "" : C.pairs[k][0] + " / " + C.pairs[k][1]; });
  }
  if (C) {
    plotted.push({x: x, y: C.least, text: names(C.which), name: "least clearance, every pair (mm)",
      mode: "lines", line: {color: "#1f77b4"}, hovertemplate: "sample %{x}: %{y:.4f} mm (%{text})<extra></extra>"});
    plotted.push({x: x, y: C.free, text: names(C.free_which),
      name: "least clearance, parts not joined at a pin (mm)", mode: "lines",
      line: {color: "#ff7f0e"}, hovertemplate: "sample %{x}: %{y:.4f} mm (%{text})<extra></extra>"});
  }
  plotted.push({x: x, y: D.margin.values, text: D.margin.joints, name: "margin 1 − |t|",
    mode: "lines", yaxis: C ? "y2" : "y", line: {color: "#2ca02c"},
    hovertemplate: "sample %{x}: %{y:.4f} (%{text})<extra></extra>"});
  var layout = {margin: {l: 60, r: 20, t: 10, b: 40}, legend: {orientation: "h", y: 1.12},
    xaxis: {title: {text: "sample"}, range: [x[0], x[N - 1]]},
    shapes: [{type: "line", xref: "x", yref: "paper", x0: x[0], x1: x[0], y0: 0, y1: 1,
      line: {color: "#d62728", width: 1.5}}]};
  if (C) {
    layout.yaxis = {title: {text: "clearance (mm)"}, domain: [0.55, 1]};
    layout.yaxis2 = {title: {text: "margin"}, domain: [0, 0.45]};
  } else {
    layout.yaxis = {title: {text: "margin 1 − |t|"}};
  }
  var gdp = document.getElementById("lf-plot");
  Plotly.newPlot(gdp, plotted, layout, {displaylogo: false, responsive: true});
  gdp.on("plotly_click", function (e) {
    var s = e.points[0].x, best = 0;
    for (var f = 0; f < N; f++) if (Math.abs(x[f] - s) < Math.abs(x[best] - s)) best = f;
    stop(); show(best);
  });

  function fmt(v, d) { return v === null || v === undefined ? "–" : v.toFixed(d); }
  function text(f) {
    var fr = D.frames[f], parts = ["sample " + fr.sample + " (motor angle " + fr.angle.toFixed(1) + "°)"];
    if (C) {
      parts.push("least clearance " + fmt(C.least[f], 4) + " mm (" + names([C.which[f]])[0] + ")");
      parts.push("not joined at a pin " + fmt(C.free[f], 4) + " mm (" + names([C.free_which[f]])[0] + ")");
    } else {
      parts.push("clearance: not checked (--no-check)");
    }
    parts.push("margin 1 − |t| " + fmt(D.margin.values[f], 4) + (D.margin.joints[f] ? " (" + D.margin.joints[f] + ")" : ""));
    return parts.join("; ");
  }
  function draw3d() {
    pending = false;
    if (shown3d === frame) return;
    shown3d = frame;
    var p = placed(frame);
    Plotly.restyle(gd3, {x: p[0], y: p[1]});
  }
  function show(f) {
    frame = f;
    scrub.value = f;
    count.textContent = "frame " + (f + 1) + " / " + N;
    readout.textContent = text(f);
    draw2d();
    Plotly.relayout(gdp, {"shapes[0].x0": x[f], "shapes[0].x1": x[f]});
    if (!pending) { pending = true; requestAnimationFrame(draw3d); }
  }
  var playing = false, t0 = null, dt = 1000 / D.fps;
  function tick(now) {
    if (!playing) return;
    if (t0 === null) t0 = now;
    if (now - t0 >= dt) { t0 = now; show((frame + 1) % N); }
    requestAnimationFrame(tick);
  }
  function stop() { playing = false; play.textContent = "play"; }
  play.addEventListener("click", function () {
    if (playing) { stop(); return; }
    playing = true; play.textContent = "pause"; t0 = null; requestAnimationFrame(tick);
  });
  scrub.addEventListener("input", function () { stop(); show(parseInt(scrub.value, 10)); });
  window.linkfabReport.show = show;
  window.linkfabReport.frame = function () { return frame; };
  show(0);
})();
"""
