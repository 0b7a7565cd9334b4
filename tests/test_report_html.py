"""report.html and preview.png of every build, and the pages of `linkfab check --html` and
`linkfab layers --html`: their content read back in Python, then opened in a real browser
(Debian's Chromium through playwright): no JavaScript errors, the scrubber moves the
drawn pose, the 3D view draws, and the clearance plot's minimum is report.json's."""

from __future__ import annotations

import hashlib
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import linkfab.pipeline.build as B
from linkfab.cli.main import main
from linkfab.model.geometry import convex_hull
from linkfab.present import assembly3d, report_html, stack

pytestmark = pytest.mark.xdist_group("test_report_html")  # its module fixtures are built once

ROOT = Path(__file__).resolve().parents[1]
JANSEN = ROOT / "designs" / "jansen-leg.toml"
FIX = ROOT / "tests" / "fixtures"
LINKFAB = str(Path(sys.executable).with_name("linkfab"))
CHROMIUM = shutil.which("chromium") or ("/usr/bin/chromium" if Path("/usr/bin/chromium").exists()
                                         else None)


@pytest.fixture(scope="module")
def jansen(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "jansen-leg"
    res = B.build(JANSEN, out, progress=False)
    return res, out


@pytest.fixture(scope="module")
def fdm_unchecked(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "fourbar-fdm"
    res = B.build(FIX / "build-fourbar-fdm.toml", out, progress=False, no_check=True)
    return res, out


def page_data(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="lf-data">(.*?)</script>', html, re.DOTALL)
    return json.loads(m.group(1).replace("<\\/", "</"))


# -- the files ---------------------------------------------------------------------------------


def test_every_build_writes_report_html_and_preview_png(jansen):
    res, out = jansen
    rep = json.loads((out / "report.json").read_text())
    for name in ("report.html", "preview.png"):
        data = (out / name).read_bytes()
        assert rep["files"][name]["sha256"] == hashlib.sha256(data).hexdigest()
    size = (out / "report.html").stat().st_size
    assert 1_000_000 < size < 10_000_000  # plotly.js alone is megabytes; the issue: < 10 MB
    im = Image.open(out / "preview.png")
    assert im.format == "PNG" and im.mode == "RGB"
    # the assembly at sample 0 (linkfab animate's 640x480 frame) beside the stack's side view
    assert im.height == 480 and im.width > 640 + 300
    px = np.asarray(im)
    for k in range(res.layering.count):  # every layer's colour is drawn
        colour = report_html.animate.LAYER_COLOURS[k]
        assert np.all(px == colour, axis=-1).sum() > 200, k


def test_the_page_is_self_contained(jansen):
    _, out = jansen
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "plotly.js v" in html  # the plotly package's bundle, inlined
    # nothing is fetched: no external script, stylesheet, image, frame or font
    assert not re.search(r'<(script|img|iframe|link)\b[^>]*\b(src|href)="(https?:)?//', html)
    assert not re.search(r"""url\(\s*["']?(https?:)?//""", html)
    assert "<link" not in html and "@import" not in html
    assert 'srcdoc="' in html  # the 2D motion: linkfab animate's page, inlined


def test_the_page_says_what_was_verified_in_the_cli_words(jansen, tmp_path, capsys):
    from linkfab.cli.main import main

    res, out = jansen
    html = (out / "report.html").read_text(encoding="utf-8")
    line = report_html.verified_line(res.report["cycle"], res.layering, res.interference)
    assert line.startswith("verified: cycle complete (min margin 0.031 at sample 192, joint D)")
    assert main(["build", str(res.linkage.source), "-o", str(tmp_path / "again"),
                 "--no-check"]) == 0
    printed = capsys.readouterr().out  # the CLI's words, the same function
    no_check = report_html.verified_line(res.report["cycle"], res.layering, None)
    assert f"  {no_check}\n" in printed
    assert f'<p id="lf-verified" class="verified">{line}</p>' in html
    assert "5 layers (proven minimal)" in html


def test_the_page_data_per_sample(jansen):
    res, out = jansen
    rep = res.report
    D = page_data((out / "report.html").read_text(encoding="utf-8"))
    assert [f["sample"] for f in D["frames"]] == list(range(360))
    # the margin from lock-up at each sample: the motion's, least where report.json says
    margin = np.array(D["margin"]["values"])
    np.testing.assert_allclose(margin, res.motion.margin, atol=1e-6)
    mm = rep["cycle"]["min_margin"]
    assert int(np.argmin(margin)) == mm["sample"] == 192 and D["margin"]["joints"][192] == "D"
    # least clearance per sample: its minimum, and its pair, are report.json's
    C = D["clearance"]
    low = int(np.argmin(C["least"]))
    mc = rep["interference"]["min_clearance"]
    assert min(C["least"]) == pytest.approx(mc["clearance"], abs=1e-6)
    assert C["pairs"][C["which"][low]] == [mc["a"], mc["b"]] == ["f", "pin-E"]
    # the parts not joined at a pin: adjacent layers, 0.5 mm apart (the layer gap)
    assert min(C["free"]) == pytest.approx(0.5, abs=1e-9)
    # each mesh once, with one rigid transform per part and frame
    names = [b["name"] for b in D["bodies"]]
    assert names == list(res.interference.parts)
    assert len(D["poses"]) == 360 and all(len(p) == 4 * len(names) for p in D["poses"])


def test_clearance_per_pose_matches_the_check(jansen):
    """Every pair that moves is measured at every pose; where the check measured it
    exactly, the two agree."""
    res, _ = jansen
    parts = list(res.parts) + list(res.parts.fasteners())
    meshes = assembly3d.meshes(parts)
    rep = res.interference
    poses = assembly3d.transforms(res.linkage, parts, res.motion.positions[rep.samples])
    cl = assembly3d.clearance(rep, parts, meshes, poses)
    index = {p.name: k for k, p in enumerate(parts)}
    plan = {k: convex_hull(m.hull[:, :2]) for k, m in enumerate(meshes)}
    z = {k: (m.hull[:, 2].min(), m.hull[:, 2].max()) for k, m in enumerate(meshes)}
    tested = 0
    for pr in rep.pairs:
        if pr.relation != "free" or pr.method == "static" or not pr.exact:
            continue
        a, b = index[pr.a], index[pr.b]
        g = assembly3d.prism_gap(plan[a], z[a], plan[b], z[b], poses[:, a], poses[:, b])
        assert g[pr.sample] == pytest.approx(pr.clearance, abs=1e-6), (pr.a, pr.b)
        assert np.all(cl.least <= g + 1e-12) and np.all(cl.free <= g + 1e-12)
        tested += 1
    assert tested >= 10
    assert np.all(cl.least <= cl.free)


def test_the_stack_side_view(jansen):
    res, _ = jansen
    lay = res.report["layering"]
    hw = res.parts.fasteners()
    sv = stack.stack_view(lay, hw, res.parts.spacers)
    svg = stack.to_svg(sv)
    # a column per pin with its span, every part at the pin on its layer, every head and nut
    for j, p in lay["pins"].items():
        assert f'id="pin:{j}"' in svg
        for comp in p["components"]:
            assert f'id="part:{comp}:{j}"' in svg
    for h in hw:
        assert f'id="hardware:{h.name}"' in svg
    # heights are to scale: each head and nut as tall as its z range, relative to the stack
    px = {s.gid: s for s in sv.shapes if s.gid}
    pin_b = px["pin:B"]
    mm = abs(pin_b.y1 - pin_b.y0) / (lay["pins"]["B"]["z"][1] - lay["pins"]["B"]["z"][0])
    for h in hw:
        s = px[f"hardware:{h.name}"]
        assert abs(s.y1 - s.y0) == pytest.approx((h.z[1] - h.z[0]) * mm, rel=1e-9)
    assert "A" in res.layering.heads_down
    a_head, a_nut = px["hardware:head-A"], px["hardware:nut-A"]
    assert max(a_head.y0, a_head.y1) > max(a_nut.y0, a_nut.y1)  # head down: below the nut


def test_a_build_without_the_3d_check_says_so(fdm_unchecked):
    _, out = fdm_unchecked
    html = (out / "report.html").read_text(encoding="utf-8")
    D = page_data(html)
    assert D["clearance"] is None and D["checked"] is False
    assert "3D interference check was skipped (--no-check)" in html
    assert "3D check skipped (--no-check)" in html
    assert "Print plates" in html and "print/plate-1.stl" in html
    assert json.loads((out / "report.json").read_text())["files"]["report.html"]


def test_a_refused_build_writes_nothing(tmp_path):
    out = tmp_path / "lock"
    r = subprocess.run([LINKFAB, "build", str(FIX / "build-lockup.toml"), "-o", str(out)],
                       check=False, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1 and "refused, nothing written" in r.stderr
    assert not out.exists() and not list(tmp_path.iterdir())


def test_check_html_shows_the_first_collision(tmp_path, capsys):
    page = tmp_path / "check.html"
    assert main(["check", str(FIX / "check-crossing-bars.toml"), "--html", str(page)]) == 1
    html = page.read_text(encoding="utf-8")
    D = page_data(html)
    assert D["mode"] == "pose" and len(D["poses"]) == 1
    assert sorted(D["hot"]) == ["crank", "rocker"]  # the pair that collides first, sample 40
    hot = {b["name"] for b in D["bodies"] if b["hot"]}
    assert hot == {"crank", "rocker"}
    assert {b["colour"] for b in D["bodies"] if b["hot"]} == {"#e60000"}
    assert "COLLISION at sample 40" in html and "Shown at sample 40" in html


def test_layers_html_shows_the_failing_pose(tmp_path, capsys):
    page = tmp_path / "layers.html"
    design = FIX / "layers-two-legs-one-crank.toml"
    assert main(["layers", str(design), "--html", str(page)]) == 1
    html = page.read_text(encoding="utf-8")
    # the figure of layers --plot: the culprits of the first rule in red, named
    assert 'id="conflict:j1"' in html and 'id="conflict:O"' in html
    assert "no collision-free stack: pin O meets j1 at sample 263" in html
    # and check --html of the same design: the same page, exit 1
    page2 = tmp_path / "check.html"
    assert main(["check", str(design), "--html", str(page2)]) == 1
    assert 'id="conflict:j1"' in page2.read_text(encoding="utf-8")


def test_layers_html_of_a_stack(tmp_path, capsys):
    page = tmp_path / "layers.html"
    assert main(["layers", str(JANSEN), "--html", str(page)]) == 0
    html = page.read_text(encoding="utf-8")
    assert html.count('id="pin:') == 7 and "data:image/png;base64," in html
    assert "5 layers" in html


def test_html_options_are_refused_up_front(tmp_path, capsys):
    missing = tmp_path / "no" / "page.html"
    assert main(["check", str(JANSEN), "--html", str(missing)]) == 2
    assert main(["layers", str(JANSEN), "--html", str(missing)]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


# -- in a browser ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (apt-get install -y chromium; "
                    ".ci/run installs it)")
    from playwright.sync_api import sync_playwright  # the test extra: never skipped

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM)
        yield b
        b.close()


def open_page(browser, path: Path):
    """The page at `path`, loaded, with the JavaScript errors it reports."""
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    errors: list[str] = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(path.as_uri())
    return page, errors


def settle(page) -> None:
    """Wait for two animation frames (the views redraw on the next one)."""
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def pixels(path: Path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def test_report_in_a_browser(browser, jansen, tmp_path):
    res, out = jansen
    page, errors = open_page(browser, out / "report.html")
    page.wait_for_function("!!(window.linkfabReport && window.linkfabReport.show)", timeout=60_000)
    page.wait_for_function("document.getElementById('lf-anim').contentDocument"
                           ".getElementById('scrub') !== null", timeout=30_000)
    settle(page)
    shots = {}
    for f in (0, 90):
        page.locator("#lf-scrub").fill(str(f))  # the user drags the scrubber
        settle(page)
        assert page.evaluate("window.linkfabReport.frame()") == f
        inner = page.frame_locator("#lf-anim").locator("#scrub")
        assert inner.input_value() == str(f)  # the 2D view follows the scrubber
        shots[f] = {}
        for name in ("lf-anim", "lf-3d"):
            p = tmp_path / f"{name}-{f}.png"
            page.locator(f"#{name}").screenshot(path=str(p))
            shots[f][name] = pixels(p)
        assert page.locator("#lf-readout").inner_text().startswith(f"sample {f} (motor angle")
    page.screenshot(path=str(tmp_path / "report.png"))
    assert errors == []
    for name in ("lf-anim", "lf-3d"):  # the drawn pose changes with the scrubber
        a, b = shots[0][name], shots[90][name]
        assert a.shape == b.shape and np.mean(np.any(a != b, axis=-1)) > 0.01, name
    # the 3D view draws: its canvas is not blank, and shows the layers' colours
    v3 = shots[0]["lf-3d"]
    assert np.mean(np.any(np.abs(v3 - 255) > 30, axis=-1)) > 0.05
    hues = {k for k in range(res.layering.count) if np.any(np.all(
        np.abs(v3 - report_html.animate.LAYER_COLOURS[k]) < 60, axis=-1))}
    assert len(hues) >= 3
    # the clearance plot's minimum is the number report.json gives
    low = page.evaluate("Math.min(...document.getElementById('lf-plot').data[0].y)")
    rep = json.loads((out / "report.json").read_text())
    assert low == pytest.approx(rep["interference"]["min_clearance"]["clearance"], abs=1e-6)
    page.close()


def test_pages_of_failing_checks_in_a_browser(browser, tmp_path, capsys):
    check = tmp_path / "check.html"
    main(["check", str(FIX / "check-crossing-bars.toml"), "--html", str(check)])
    page, errors = open_page(browser, check)
    page.wait_for_function("window.linkfabReport !== undefined", timeout=60_000)
    settle(page)
    shot = tmp_path / "check.png"
    page.locator("#lf-3d").screenshot(path=str(shot))
    px = pixels(shot)
    red = np.all(np.abs(px - (230, 0, 0)) < 90, axis=-1) & (px[..., 1] < 60)
    assert red.mean() > 0.005  # the colliding parts, in red
    assert errors == []
    page.close()
    layers = tmp_path / "layers.html"
    main(["layers", str(FIX / "layers-two-legs-one-crank.toml"), "--html", str(layers)])
    page, errors = open_page(browser, layers)
    assert page.locator("[id='conflict:j1']").count() == 1
    page.screenshot(path=str(tmp_path / "layers.png"))
    assert errors == []
    page.close()


def test_an_unchecked_fdm_report_in_a_browser(browser, fdm_unchecked, tmp_path):
    _, out = fdm_unchecked
    page, errors = open_page(browser, out / "report.html")
    page.wait_for_function("!!(window.linkfabReport && window.linkfabReport.show)", timeout=60_000)
    page.locator("#lf-scrub").fill("10")
    settle(page)
    assert "clearance: not checked (--no-check)" in page.locator("#lf-readout").inner_text()
    assert page.evaluate("document.getElementById('lf-plot').data.length") == 1  # the margin
    page.screenshot(path=str(tmp_path / "fdm.png"))
    assert errors == []
    page.close()


def test_the_page_colours_by_the_builds_own_layering(jansen, monkeypatch):
    """animate.scene lays the design out again; a build hands it the stack it has."""
    res, _ = jansen
    from linkfab.layering import assign

    def never(*a, **k):
        raise AssertionError("laid out again")

    monkeypatch.setattr(assign, "assign_layers", never)
    sc = report_html.build_scene(res)
    assert sc.layers == dict(res.layering.layer) and sc.frames == 360
    assert assign.assign_layers is never  # put back
