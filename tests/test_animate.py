"""`linkfab animate`: GIF frames re-read with Pillow (count, size, motion, the colour of a
part's layer where the part is), the HTML page parsed (its frames, no network), MP4
through the encoder's interface, bad input refused with one line and nothing written, a
lock-up animated up to where it locks, and no CAD kernel imported."""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import linkfab
from linkfab.cli.main import main
from linkfab.fabrication.parts import component_profiles
from linkfab.model.geometry import component_frames
from linkfab.present import animate as A

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = ROOT / "designs"
JANSEN = DESIGNS / "jansen-leg.toml"
LOCKUP = ROOT / "tests" / "fixtures" / "fourbar-lockup.toml"
FIVEBAR = ROOT / "tests" / "fixtures" / "fivebar-two-motors.toml"


def gif_frames(path: Path) -> list[np.ndarray]:
    im = Image.open(path)
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(np.asarray(im.convert("RGB")))
    return out


def nothing_left(d: Path) -> bool:
    return not any(d.iterdir())


@pytest.fixture(scope="module")
def jansen_gif(tmp_path_factory):
    out = tmp_path_factory.mktemp("gif") / "jansen.gif"
    assert main(["animate", str(JANSEN), "-o", str(out), "--frames", "36",
                 "--size", "480x360", "--fps", "12"]) == 0
    return out


def test_gif_frames_size_and_motion(jansen_gif):
    im = Image.open(jansen_gif)
    assert im.n_frames == 36 and im.size == (480, 360)
    assert im.info["loop"] == 0
    durations = []
    for k in range(im.n_frames):
        im.seek(k)
        durations.append(im.info["duration"])
    assert set(durations) == {80, 90} and sum(durations) == 3000  # 36 frames at 12 fps
    frames = gif_frames(jansen_gif)
    assert all(f.shape == (360, 480, 3) for f in frames)
    changed = np.any(frames[0] != frames[9], axis=-1).mean()
    assert changed > 0.01  # the linkage moved (a tenth of the cycle)


def free_point(lk, sc, c: int, k: int):
    """A point well inside component c at frame k (mm) that no higher part, hole, pin,
    foot mark or trace path comes near, or None."""
    names = list(lk.components)
    prof = component_profiles(lk)
    T = sc.transforms[k]

    def placed(j):
        th = math.atan2(T[j, 1, 0], T[j, 0, 0])
        return prof[names[j]].transformed(th, T[j, :, 2])

    me = placed(c)
    above = [placed(j) for j in sc.order[sc.order.index(c) + 1:]]
    holes = [h.center for p in [me, *above] for h in p.holes]
    joints = sc.positions[k]
    trail = sc.positions[: k + 1, list(sc.traces)].reshape(-1, 2)
    x0, y0, x1, y1 = me.bounds
    for x in np.linspace(x0, x1, 25):
        for y in np.linspace(y0, y1, 25):
            q = np.array([x, y])
            if not me.contains(q, margin=1.0):
                continue
            if any(p.boundary_distance(q) > -1.0 for p in above):
                continue
            near = np.vstack([joints, holes, trail])
            if np.min(np.linalg.norm(near - q, axis=1)) < 6.0:  # pins, motor squares, marks
                continue
            return q
    return None


def test_a_part_has_its_layer_colour_where_it_is(jansen_gif):
    lk = linkfab.load(JANSEN)
    sc = A.scene(lk, frames=36, size=(480, 360))
    lay = linkfab.assign_layers(lk)
    frames = gif_frames(jansen_gif)
    checked = 0
    for k in (0, 7, 20):
        for c, name in enumerate(lk.components):
            q = free_point(lk, sc, c, k)
            if q is None:
                continue
            x, y = np.round(sc.view.to_pixels(q)).astype(int)
            assert tuple(frames[k][y, x]) == A.LAYER_COLOURS[lay.layer[name]], (k, name)
            checked += 1
    assert checked >= 10


def test_feet_on_the_ground_are_marked(jansen_gif):
    lk = linkfab.load(JANSEN)
    sc = A.scene(lk, frames=36, size=(480, 360))
    assert sc.feet == (lk.joint_index("G"),) and sc.contact.all()  # one foot: always down
    frames = gif_frames(jansen_gif)
    x, y = np.round(sc.view.to_pixels(sc.positions[12, lk.joint_index("G")])).astype(int)
    assert tuple(frames[12][y, x]) == A.GROUND
    assert sc.text[12][2] == "feet on the ground: G (1 of 1)"
    assert sc.text[12][1].startswith("motor O: 120.0°   margin 1-|t|: ")
    m = linkfab.simulate(lk, samples=36)
    t = m.triangle_margins[12]
    assert f"{t.min():.3f} ({m.triangle_joints[int(np.argmin(t))]})" in sc.text[12][1]


def test_html_is_self_contained_and_holds_every_frame(tmp_path):
    out = tmp_path / "j.html"
    assert main(["animate", str(JANSEN), "-o", str(out), "--frames", "90"]) == 0
    page = out.read_text(encoding="utf-8")
    assert "http://" not in page and "https://" not in page
    assert not re.search(r"<script[^>]*\bsrc\s*=", page) and "<link" not in page
    assert 'type="range"' in page and 'id="play"' in page
    data = json.loads(re.search(
        r'<script type="application/json" id="linkfab-data">(.*?)</script>', page, re.DOTALL
    ).group(1))
    assert len(data["frames"]) == 90 and data["fps"] == 30
    lk = linkfab.load(JANSEN)
    m = linkfab.simulate(lk, samples=90)
    T = component_frames(lk, m.positions)
    k = 33
    got = np.array(data["frames"][k]["T"]).reshape(-1, 4)
    np.testing.assert_allclose(got[:, 0], T[k, :, 0, 0], atol=1e-6)
    np.testing.assert_allclose(got[:, 1], T[k, :, 1, 0], atol=1e-6)
    np.testing.assert_allclose(got[:, 2:], T[k, :, :, 2], atol=1e-3)
    xy = np.array(data["frames"][k]["xy"]).reshape(-1, 2)
    np.testing.assert_allclose(xy, m.positions[k], atol=1e-3)
    assert data["frames"][k]["text"][1].startswith("motor O: 132.0°")
    assert data["frames"][k]["down"] == [1]
    assert {p["name"] for p in data["parts"]} == set(lk.components)
    lay = linkfab.assign_layers(lk)
    assert all(p["colour"] == A.hex_colour(A.LAYER_COLOURS[lay.layer[p["name"]]])
               for p in data["parts"])
    assert out.stat().st_size < 400_000


@pytest.mark.skipif(shutil.which("node") is None, reason="node is not installed")
def test_html_script_draws_every_frame(tmp_path):
    """The page's script runs (node, with a stub canvas): scrubbing to each frame draws
    it and writes its readout."""
    out = tmp_path / "l.html"
    assert main(["animate", str(LOCKUP), "-o", str(out), "--frames", "90"]) == 1
    page = out.read_text(encoding="utf-8")
    data = re.search(r'(<script type="application/json".*?</script>)', page, re.DOTALL).group(1)
    script = re.findall(r"<script>(.*?)</script>", page, re.DOTALL)[0]
    harness = r"""
const texts = []; let listeners = {}; let strokes = 0;
const ctx = new Proxy({}, {get(t, k) {
  if (k in t) return t[k];
  if (k === "fillText") return (s) => texts.push(s);
  if (k === "measureText") return (s) => ({width: 7 * String(s).length});
  if (k === "stroke") return () => { strokes++; };
  return () => {};
}, set(t, k, v) { t[k] = v; return true; }});
const els = {};
function el(id) {
  if (!els[id]) els[id] = {id, value: 0, textContent: "", getContext: () => ctx,
    addEventListener: (ev, fn) => { listeners[id + ":" + ev] = fn; }};
  if (id === "linkfab-data") els[id].textContent = DATA;
  return els[id];
}
global.document = {getElementById: el};
global.Path2D = class { moveTo() {} lineTo() {} closePath() {} };
global.requestAnimationFrame = () => 0;
eval(SCRIPT);
const D = JSON.parse(DATA);
const n = D.frames.length;
for (let f = 0; f < n; f++) { texts.length = 0; els.scrub.value = String(f);
  listeners["scrub:input"]();
  if (texts[0] !== D.frames[f].text[0]) throw new Error("frame " + f + ": " + texts[0]); }
console.log(JSON.stringify({n, last: texts.slice(0, 3), count: els.count.textContent,
                            play: els.play.textContent, strokes}));
"""
    inner = re.search(r">(.*)</script>", data, re.DOTALL).group(1)
    js = (f"const DATA = {json.dumps(inner)};\nconst SCRIPT = {json.dumps(script)};\n"
          + harness)
    (tmp_path / "run.js").write_text(js)
    r = subprocess.run(["node", str(tmp_path / "run.js")], capture_output=True, text=True,
                       timeout=60, check=False)
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    # 4° a frame: frames 0..33 (0..132°), then the lock-up at 136°
    assert res["n"] == 35 and res["count"] == "frame 35 / 35" and res["play"] == "play"
    assert res["last"][2].startswith("LOCKS UP at motor angle 136.00°")
    assert res["strokes"] > 35


def test_lockup_animates_the_valid_part_and_marks_it(tmp_path, capsys):
    out = tmp_path / "l.gif"
    assert main(["animate", str(LOCKUP), "-o", str(out)]) == 1
    cap = capsys.readouterr()
    err = [x for x in cap.err.splitlines() if x]
    assert len(err) == 1 and err[0].startswith("linkfab: ") and "Traceback" not in cap.err
    assert "locks up at motor angle 136.00°" in err[0] and "cannot place C" in err[0]
    assert "coloured by component: no layering" in cap.out
    frames = gif_frames(out)
    assert len(frames) == 137  # samples 0..135, then the lock-up frame
    lk = linkfab.load(LOCKUP)
    sc = A.scene(lk)
    assert list(sc.samples[-2:]) == [135, 135]
    m = linkfab.simulate(lk, strict=False)
    x, y = np.round(sc.view.to_pixels(m.positions[135, lk.joint_index("C")])).astype(int)
    red = np.all(frames[-1][y - 12:y + 13, x - 12:x + 13] == A.LOCK, axis=-1)
    assert red.sum() > 20 and not np.all(frames[-2][y - 12:y + 13, x - 12:x + 13] == A.LOCK,
                                         axis=-1).any()


@pytest.mark.parametrize("args,words", [
    (["-o", "{d}/x.avi"], "unknown animation format '.avi'"),
    (["-o", "{d}/x"], "unknown animation format '(no extension)'"),
    (["-o", "{d}/x.gif", "--frames", "0"], "--frames 0: expected 1 to"),
    (["-o", "{d}/x.gif", "--frames", "many"], "--frames 'many'"),
    (["-o", "{d}/x.gif", "--size", "100x80"], "--size 100x80: too small"),
    (["-o", "{d}/x.gif", "--size", "640"], "expected WIDTHxHEIGHT"),
    (["-o", "{d}/x.gif", "--fps", "0"], "--fps 0"),
    (["-o", "{d}/x.gif", "--frames", "20000", "--size", "3840x2160"], "holds every frame"),
    (["-o", "{d}/no/x.gif"], "does not exist"),
])
def test_bad_input_one_line_exit_2_nothing_written(tmp_path, capsys, args, words):
    d = tmp_path / "out"
    d.mkdir()
    rc = main(["animate", str(JANSEN), *[a.format(d=d) for a in args]])
    err = capsys.readouterr().err
    assert rc == 2
    lines = [x for x in err.splitlines() if x]
    assert len(lines) == 1 and lines[0].startswith("linkfab: error: ") and words in lines[0]
    assert nothing_left(d)


def test_bad_design_exit_2(tmp_path, capsys):
    bad = ROOT / "tests" / "fixtures" / "bad-undefined-joint.toml"
    assert main(["animate", str(bad), "-o", str(tmp_path / "x.gif")]) == 2
    assert "undefined joint 'X'" in capsys.readouterr().err
    assert nothing_left(tmp_path)


def test_mp4_without_the_encoder_names_the_package(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails
    assert main(["animate", str(JANSEN), "-o", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err
    assert "needs the package imageio-ffmpeg" in err and "pip install imageio-ffmpeg" in err
    assert nothing_left(tmp_path)


def test_mp4_frames_go_to_the_encoder(tmp_path, capsys, monkeypatch):
    """With imageio-ffmpeg installed, every frame goes to its `write_frames` as RGB bytes
    and the file appears only when the encoder is done (a stand-in records the calls)."""
    import types

    seen: dict = {"frames": []}

    def write_frames(path, size, **kw):
        seen.update(path=path, size=size, **kw)
        try:
            while True:  # primed with send(None), as imageio-ffmpeg's own generator is
                frame = yield
                if frame is not None:
                    seen["frames"].append(frame)
        except GeneratorExit:
            Path(path).write_bytes(b"mp4" + b"".join(seen["frames"])[:100])

    monkeypatch.setitem(sys.modules, "imageio_ffmpeg",
                        types.SimpleNamespace(write_frames=write_frames))
    out = tmp_path / "x.mp4"
    assert main(["animate", str(FIVEBAR), "-o", str(out), "--frames", "10",
                 "--size", "320x240", "--fps", "24"]) == 0
    assert len(seen["frames"]) == 10 and all(len(f) == 320 * 240 * 3 for f in seen["frames"])
    assert seen["size"] == (320, 240) and seen["fps"] == 24 and "-f" in seen["output_params"]
    assert seen["path"] != str(out) and out.read_bytes()[:3] == b"mp4"
    assert [p.name for p in tmp_path.iterdir()] == ["x.mp4"]
    assert main(["animate", str(FIVEBAR), "-o", str(tmp_path / "odd.mp4"),
                 "--frames", "10", "--size", "321x240"]) == 2
    assert "even width and height" in capsys.readouterr().err


def test_a_failed_write_leaves_nothing(tmp_path, monkeypatch, capsys):
    def broken(sc):
        yield from []
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(A, "render", broken)
    assert main(["animate", str(JANSEN), "-o", str(tmp_path / "x.gif"), "--frames", "5"]) == 2
    assert "No space left on device" in capsys.readouterr().err
    assert nothing_left(tmp_path)


# (the strandbeest, whose layering alone takes 10 s, is animated by README's example)
@pytest.mark.parametrize("design", sorted(p.name for p in DESIGNS.glob("*.toml")
                                          if p.stem != "strandbeest-3leg")
                         + ["fivebar-two-motors.toml"])
def test_every_design_animates(tmp_path, design):
    path = DESIGNS / design if (DESIGNS / design).exists() else FIVEBAR
    out = tmp_path / "a.gif"
    assert main(["animate", str(path), "-o", str(out), "--frames", "12",
                 "--size", "320x240"]) == 0
    frames = gif_frames(out)
    assert len(frames) == 12 and frames[0].shape == (240, 320, 3)
    assert np.any(frames[0] != frames[6])


def test_oscillating_profile_is_resampled_along_its_index():
    lk = linkfab.load(DESIGNS / "peaucellier-lipkin.toml")
    phi = lk.motion.phi()
    angles, samples = A.frame_angles(lk, 2 * len(phi))
    assert samples is None
    np.testing.assert_allclose(angles[::2], phi, atol=1e-12)
    assert np.degrees(angles).max() == pytest.approx(45.0, abs=0.01)
    sc = A.scene(lk, frames=144, size=(320, 240))
    assert sc.frames == 144 and sc.lock is None and sc.feet == ()
    assert sc.text[36][1].startswith(f"motor Q: {np.degrees(angles[36]):.1f}°")


def test_two_motors_each_read_out():
    lk = linkfab.load(FIVEBAR)
    sc = A.scene(lk, frames=12, size=(320, 240))
    # O1 turns ccw at speed 1, O2 at speed 2 with a phase of 30°
    assert sc.text[1][1].startswith("motor O1: 30.0°  motor O2: 90.0°")


def test_animate_does_not_import_cad_libraries(tmp_path):
    code = (
        "import sys; from linkfab.cli.main import main;"
        f"rc = main(['animate', {str(JANSEN)!r}, '-o', {str(tmp_path / 'a.html')!r},"
        " '--frames', '4']);"
        "bad = [m for m in ('build123d', 'OCP', 'trimesh', 'manifold3d', 'matplotlib')"
        " if m in sys.modules]; print(bad); sys.exit(rc or (1 if bad else 0))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr
