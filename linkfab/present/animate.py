"""Animations of the motion cycle: GIF (Pillow), one self-contained HTML file (a canvas
and a small script of linkfab's own) and MP4 (through imageio-ffmpeg, when installed).

Every part is drawn as its real outline, the profile the build cuts
(`fabrication.parts.component_profiles`: hull grown by bar_width/2, minus its holes),
discretised once and moved per frame by its component's rigid frame
(`model.geometry.component_frames`); parts are coloured by layer (`assign_layers` on the
design's motion; when no layering exists, by component, and the scene says so) and drawn
from the lowest layer up, with the pins on top. The trace paths build up as the cycle
runs; a readout gives the frame, each motor's angle and the margin 1 − |t| with its
joint, and for a walker (`kinematics.gait`) which feet are on the ground, marked in green.
A motion that locks up is animated up to its last valid frame, followed by a frame that
marks the joints that cannot be placed (red X) and says where.

Nothing here imports build123d, trimesh or matplotlib: a scene is numpy arrays, frames
are drawn with Pillow's ImageDraw (supersampled 2x and box-filtered for antialiasing).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from linkfab.errors import LinkfabError
from linkfab.present.scene import (  # noqa: F401  (the scene's API, public here too)
    BACKGROUND,
    DEFAULT_FRAMES,
    DEFAULT_SIZE,
    EDGE,
    GROUND,
    LAYER_COLOURS,
    LOCK,
    PIN,
    STRIP,
    SUPERSAMPLE,
    TEXT,
    TRACE_COLOURS,
    Scene,
    View,
    frame_angles,
    hex_colour,
    scene,
)

FORMATS = {".gif": "gif", ".html": "html", ".htm": "html", ".mp4": "mp4"}
DEFAULT_FPS = 30.0
MIN_SIZE = (240, 180)
MAX_SIZE = (3840, 2160)
MAX_FRAMES = 20_000
MAX_FPS = 100.0
MAX_RASTER_PIXELS = 400_000_000
"""A GIF holds every frame in memory until it is written: frames × width × height at most."""
LOCK_HOLD_MS = 1500

# -- options -------------------------------------------------------------------------------


def output_format(path: str | Path) -> str:
    """"gif", "html" or "mp4" from the file name; LinkfabError for another extension, or
    for .mp4 without the encoder package (imageio-ffmpeg)."""
    suffix = Path(path).suffix.lower()
    fmt = FORMATS.get(suffix)
    if fmt is None:
        raise LinkfabError(
            f"-o {path}: unknown animation format {suffix or '(no extension)'!r}: give a "
            "name ending in .gif, .html or .mp4")
    if fmt == "mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise LinkfabError(
                f"-o {path}: writing .mp4 needs the package imageio-ffmpeg, which is not "
                "installed (pip install imageio-ffmpeg); write a .gif or .html instead"
            ) from None
    return fmt


def parse_size(text: str | tuple[int, int] | None) -> tuple[int, int]:
    """--size "WxH" in pixels (default DEFAULT_SIZE), within MIN_SIZE … MAX_SIZE."""
    if text is None:
        return DEFAULT_SIZE
    if isinstance(text, str):
        m = re.fullmatch(r"\s*(\d{1,6})\s*[xX×]\s*(\d{1,6})\s*", text)
        if not m:
            raise LinkfabError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 640x480")
        w, h = int(m.group(1)), int(m.group(2))
    else:
        w, h = (int(v) for v in text)
    shown = f"{w}x{h}"
    if w < MIN_SIZE[0] or h < MIN_SIZE[1]:
        raise LinkfabError(f"--size {shown}: too small: at least {MIN_SIZE[0]}x{MIN_SIZE[1]} "
                           "pixels (the readout and the linkage need room)")
    if w > MAX_SIZE[0] or h > MAX_SIZE[1]:
        raise LinkfabError(f"--size {shown}: too large: at most {MAX_SIZE[0]}x{MAX_SIZE[1]} pixels")
    return w, h


def parse_frames(text: str | int | None) -> int | None:
    """--frames N: 1 … MAX_FRAMES (None: the default)."""
    if text is None:
        return None
    try:
        n = int(text)
    except (TypeError, ValueError):
        raise LinkfabError(f"--frames {text!r}: expected a whole number of frames") from None
    if not 1 <= n <= MAX_FRAMES:
        raise LinkfabError(f"--frames {n}: expected 1 to {MAX_FRAMES} frames")
    return n


def parse_fps(text: str | float | None) -> float:
    """--fps: frames per second, more than 0 and at most MAX_FPS (default DEFAULT_FPS)."""
    if text is None:
        return DEFAULT_FPS
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise LinkfabError(f"--fps {text!r}: expected a number of frames per second") from None
    if not (0 < v <= MAX_FPS):
        raise LinkfabError(f"--fps {text}: expected more than 0 and at most {MAX_FPS:g} frames "
                           "per second")
    return v


def check_raster(fmt: str, frames: int, size: tuple[int, int]) -> None:
    """Refuse a GIF too large to hold in memory (MAX_RASTER_PIXELS)."""
    w, h = size
    if fmt == "gif" and frames * w * h > MAX_RASTER_PIXELS:
        most = MAX_RASTER_PIXELS // (w * h)
        raise LinkfabError(
            f"--frames {frames} at {w}x{h}: a GIF holds every frame in memory; at most "
            f"{MAX_RASTER_PIXELS:.0e} pixels in all ({most} frames at this size): give fewer "
            "frames, a smaller --size, or write .html")
    if fmt == "mp4" and (w % 2 or h % 2):
        raise LinkfabError(f"--size {w}x{h}: an .mp4 (H.264) needs an even width and height")


# -- raster frames (Pillow) ------------------------------------------------------------------


def _font(px: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=px)
    except (TypeError, OSError, ImportError):  # no FreeType: the small bitmap font
        return ImageFont.load_default()


def _base(sc: Scene):
    """The canvas every frame starts from (supersampled): background, strips, legend."""
    from PIL import Image, ImageDraw

    ss = SUPERSAMPLE
    w, h = sc.size[0] * ss, sc.size[1] * ss
    img = Image.new("RGB", (w, h), BACKGROUND)
    d = ImageDraw.Draw(img)
    d.rectangle((0, 0, w, sc.header * ss), fill=STRIP)
    d.rectangle((0, h - sc.footer * ss, w, h), fill=STRIP)
    font = _font(sc.font_px * ss)
    y = h - sc.footer * ss + (sc.footer * ss - sc.font_px * ss) // 2
    x = 6 * ss
    if sc.layers is not None:
        count = max(sc.layers.values()) + 1
        d.text((x, y), "layers:", fill=TEXT, font=font)
        x += int(d.textlength("layers: ", font=font))
        for k in range(count):
            label = str(k)
            box = sc.font_px * ss
            if x + box + d.textlength(label, font=font) > w:
                break
            d.rectangle((x, y, x + box, y + box), fill=LAYER_COLOURS[k % len(LAYER_COLOURS)],
                        outline=EDGE)
            x += box + ss * 2
            d.text((x, y), label, fill=TEXT, font=font)
            x += int(d.textlength(label + " ", font=font))
    else:
        d.text((x, y), sc.note, fill=TEXT, font=font)
    return img


def render(sc: Scene) -> Iterator:
    """The frames as RGB Pillow images of `sc.size`, one per frame, in order."""
    from PIL import ImageDraw

    ss = SUPERSAMPLE
    base = _base(sc)
    font = _font(sc.font_px)
    line = round(sc.font_px * 1.3)
    view = View(sc.view.scale * ss, sc.view.ox * ss, sc.view.oy * ss)
    # every outline and hole point in x̄, with its component, transformed at once per frame
    polys = [(c, p) for c in range(len(sc.outlines)) for p in (sc.outlines[c], *sc.holes[c])]
    ci = np.concatenate([np.full(len(p), c) for c, p in polys])
    P = np.concatenate([p for _, p in polys])
    ends = np.cumsum([len(p) for _, p in polys])[:-1]
    first = {}
    k = 0
    for c in range(len(sc.outlines)):
        first[c] = (k, 1 + len(sc.holes[c]))
        k += 1 + len(sc.holes[c])
    trace_px = view.to_pixels(sc.positions[:, list(sc.traces)]) if sc.traces else None
    joints_px = view.to_pixels(sc.positions)
    pins = [sc.linkage.joint_index(p) for p in sc.linkage.pins]
    motors = [sc.linkage.joint_index(mo.joint) for mo in sc.linkage.motors]
    rp = max(sc.pin_radius * view.scale, 1.5 * ss)
    for f in range(sc.frames):
        img = base.copy()
        d = ImageDraw.Draw(img)
        Tf = sc.transforms[f][ci]  # (Q, 2, 3)
        W = np.einsum("qij,qj->qi", Tf[..., :2], P) + Tf[..., 2]
        parts = np.split(view.to_pixels(W), ends)
        for c in sc.order:
            k0, cnt = first[c]
            _draw_part(img, d, parts[k0], parts[k0 + 1:k0 + cnt], sc.colours[c], ss)
        if trace_px is not None:
            for t in range(trace_px.shape[1]):
                path = trace_px[: f + 1, t]
                path = path[np.isfinite(path).all(axis=1)]
                if len(path) > 1:
                    d.line(path.ravel().tolist(), fill=TRACE_COLOURS[t % len(TRACE_COLOURS)],
                           width=max(1, round(1.5 * ss)), joint="curve")
        xy = joints_px[f]
        for k in pins:
            x, y = xy[k]
            d.ellipse((x - rp, y - rp, x + rp, y + rp), fill=PIN)
        for k in motors:
            x, y = xy[k]
            q = rp * 2.2
            d.rectangle((x - q, y - q, x + q, y + q), outline=TEXT, width=ss)
        if sc.contact is not None:
            for k, down in zip(sc.feet, sc.contact[f]):
                if down:
                    x, y = xy[k]
                    q = rp * 3
                    d.line((x - q, y + rp * 1.6, x + q, y + rp * 1.6), fill=GROUND, width=2 * ss)
                    d.ellipse((x - rp * 1.3, y - rp * 1.3, x + rp * 1.3, y + rp * 1.3),
                              fill=GROUND)
        last = sc.lock is not None and f == sc.frames - 1
        if last:
            for name in sc.lock[0]:
                x, y = xy[sc.linkage.joint_index(name)]
                q = rp * 4
                d.line((x - q, y - q, x + q, y + q), fill=LOCK, width=3 * ss)
                d.line((x - q, y + q, x + q, y - q), fill=LOCK, width=3 * ss)
        out = img.reduce(ss) if ss > 1 else img
        d = ImageDraw.Draw(out)  # text at the final size: FreeType antialiases it
        for r, text in enumerate(sc.text[f]):
            colour = LOCK if (last and r == 2) else TEXT
            d.text((6, line // 4 + r * line), text, fill=colour, font=font)
        yield out


def _draw_part(img, d, outline: np.ndarray, holes: list[np.ndarray], colour, ss: int) -> None:
    """Fill one part (its outline minus its holes) with `colour` and stroke its edges.

    The holes show what lies below: each hole's small box is kept before the part is
    filled and pasted back through the hole's shape."""
    from PIL import Image, ImageDraw

    W, H = img.size
    kept = []
    for hl in holes:
        x0, y0 = np.floor(hl.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(hl.max(axis=0)).astype(int) + 2
        x0, y0, x1, y1 = max(int(x0), 0), max(int(y0), 0), min(int(x1), W), min(int(y1), H)
        if x1 > x0 and y1 > y0:
            kept.append((hl, (x0, y0, x1, y1), img.crop((x0, y0, x1, y1))))
    d.polygon(outline.ravel().tolist(), fill=colour)
    for hl, box, under in kept:
        mask = Image.new("L", (box[2] - box[0], box[3] - box[1]), 0)
        ImageDraw.Draw(mask).polygon((hl - np.array(box[:2])).ravel().tolist(), fill=255)
        img.paste(under, box, mask)
    d.line(np.vstack([outline, outline[:1]]).ravel().tolist(), fill=EDGE, width=ss)
    for hl in holes:
        d.line(np.vstack([hl, hl[:1]]).ravel().tolist(), fill=EDGE, width=ss)


def palette_colours(sc: Scene) -> list[tuple[int, int, int]]:
    """The GIF palette: every colour the scene draws exactly, then a 6x6x6 cube for the
    antialiased edges (256 colours at most)."""
    keys = [BACKGROUND, STRIP, EDGE, PIN, TEXT, LOCK, GROUND, *TRACE_COLOURS, *LAYER_COLOURS]
    cube = [(r, g, b) for r in range(0, 256, 51) for g in range(0, 256, 51)
            for b in range(0, 256, 51)]
    out = list(dict.fromkeys(keys + cube))
    return out[:256]


def write_gif(sc: Scene, path: str | Path, fps: float = DEFAULT_FPS) -> None:
    """Write the animation as a looping GIF (every frame quantised to one fixed palette,
    so each part's colour is exact)."""
    from PIL import Image

    pal = Image.new("P", (1, 1))
    flat = [v for c in palette_colours(sc) for v in c]
    pal.putpalette(flat + [0] * (768 - len(flat)))
    frames = (im.quantize(palette=pal, dither=Image.Dither.NONE) for im in render(sc))
    # GIF delays are whole centiseconds: round the frames' start times, not each delay,
    # so that the cycle lasts frames/fps (12 fps: 80, 90, 80, … ms)
    ticks = np.round(np.arange(sc.frames + 1) * (100.0 / fps)).astype(int)
    durations = [10 * max(1, int(v)) for v in np.diff(ticks)]
    if sc.lock is not None:
        durations[-1] = max(durations[-1], LOCK_HOLD_MS)
    first = next(frames)
    with open(path, "wb") as fh:
        first.save(fh, format="GIF", save_all=True, append_images=frames, duration=durations,
                   loop=0, optimize=False)


def write_mp4(sc: Scene, path: str | Path, fps: float = DEFAULT_FPS) -> None:
    """Write the animation as H.264 MP4 through imageio-ffmpeg (see `output_format`)."""
    import imageio_ffmpeg

    gen = imageio_ffmpeg.write_frames(
        str(path), sc.size, fps=fps, codec="libx264", pix_fmt_in="rgb24",
        pix_fmt_out="yuv420p", macro_block_size=1, output_params=["-f", "mp4"])
    gen.send(None)
    try:
        for im in render(sc):
            gen.send(im.tobytes())
    finally:
        gen.close()


# -- HTML ----------------------------------------------------------------------------------


def html_data(sc: Scene, fps: float = DEFAULT_FPS) -> dict:
    """The data the HTML page plays: the parts once (outline and holes in x̄, mm), then per
    frame each component's frame [cos, sin, tx, ty], the joints, the readout and the feet
    on the ground."""
    lk = sc.linkage
    names = tuple(lk.components)
    T = sc.transforms
    rot = np.round(np.stack([T[..., 0, 0], T[..., 1, 0]], axis=-1), 7)
    shift = np.round(T[..., :, 2], 4)
    Tf = np.concatenate([rot, shift], axis=-1)  # (N, C, 4)
    xy = np.round(sc.positions, 4)
    frames = []
    for f in range(sc.frames):
        fr = {"T": Tf[f].ravel().tolist(),
              "xy": np.where(np.isfinite(xy[f]), xy[f], 0.0).ravel().tolist(),
              "text": list(sc.text[f])}
        if sc.contact is not None:
            fr["down"] = [int(v) for v in sc.contact[f]]
        frames.append(fr)
    return {
        "name": lk.name,
        "width": sc.size[0],
        "height": sc.size[1],
        "header": sc.header,
        "footer": sc.footer,
        "font_px": sc.font_px,
        "fps": fps,
        "view": [sc.view.scale, sc.view.ox, sc.view.oy],
        "note": sc.note,
        "layers": None if sc.layers is None else max(sc.layers.values()) + 1,
        "layer_colours": [hex_colour(c) for c in LAYER_COLOURS],
        "parts": [
            {"name": names[c], "index": c, "colour": hex_colour(sc.colours[c]),
             "layer": None if sc.layers is None else sc.layers[names[c]],
             "outline": np.round(sc.outlines[c], 4).ravel().tolist(),
             "holes": [np.round(hl, 4).ravel().tolist() for hl in sc.holes[c]]}
            for c in sc.order
        ],
        "joints": list(lk.joint_names),
        "pins": [lk.joint_index(p) for p in lk.pins],
        "motors": [lk.joint_index(mo.joint) for mo in lk.motors],
        "traces": list(sc.traces),
        "trace_colours": [hex_colour(c) for c in TRACE_COLOURS],
        "feet": list(sc.feet),
        "pin_radius": sc.pin_radius,
        "lock": None if sc.lock is None else {"joints": list(sc.lock[0]), "text": sc.lock[1]},
        "frames": frames,
    }


def write_html(sc: Scene, path: str | Path, fps: float = DEFAULT_FPS) -> None:
    """Write one self-contained HTML page (no network): a canvas, play/pause, a scrubber
    over the frames and the readout."""
    data = json.dumps(html_data(sc, fps), separators=(",", ":"), allow_nan=False)
    data = data.replace("</", "<\\/")  # never closes the script element
    title = (sc.linkage.name.replace("&", "&amp;").replace("<", "&lt;")
             .replace(">", "&gt;"))
    page = (_HTML.replace("%TITLE%", title).replace("%W%", str(sc.size[0]))
            .replace("%H%", str(sc.size[1])).replace("%N%", str(sc.frames - 1))
            .replace("%DATA%", data))
    Path(path).write_text(page, encoding="utf-8")


def write(sc: Scene, path: str | Path, fmt: str, fps: float = DEFAULT_FPS) -> None:
    """Write the scene in format `fmt` ("gif", "html", "mp4") to `path`."""
    {"gif": write_gif, "html": write_html, "mp4": write_mp4}[fmt](sc, path, fps)


_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>%TITLE% (linkfab animate)</title>
<style>
body{font-family:sans-serif;margin:12px;background:#fff;color:#000}
#bar{display:flex;gap:8px;align-items:center;margin:6px 0;width:%W%px}
#scrub{flex:1}
canvas{border:1px solid #ccc}
</style></head><body>
<canvas id="view" width="%W%" height="%H%"></canvas>
<div id="bar"><button id="play" type="button">pause</button>
<input id="scrub" type="range" min="0" max="%N%" value="0" step="1">
<span id="count"></span></div>
<script type="application/json" id="linkfab-data">%DATA%</script>
<script>
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("linkfab-data").textContent);
  var cv = document.getElementById("view"), ctx = cv.getContext("2d");
  var play = document.getElementById("play"), scrub = document.getElementById("scrub");
  var count = document.getElementById("count");
  var S = D.view[0], OX = D.view[1], OY = D.view[2], N = D.frames.length;
  function ring(p, flat) {
    p.moveTo(flat[0], flat[1]);
    for (var i = 2; i < flat.length; i += 2) p.lineTo(flat[i], flat[i + 1]);
    p.closePath();
  }
  var parts = D.parts.map(function (q) {
    var p = new Path2D();
    ring(p, q.outline);
    q.holes.forEach(function (h) { ring(p, h); });
    return {path: p, colour: q.colour, index: q.index};
  });
  function px(x, y) { return [OX + S * x, OY - S * y]; }
  function draw(f) {
    var fr = D.frames[f], W = D.width, H = D.height, k, i;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, W, H);
    ctx.fillStyle = "#f0f0f0"; ctx.fillRect(0, 0, W, D.header);
    ctx.fillRect(0, H - D.footer, W, D.footer);
    for (k = 0; k < parts.length; k++) {
      var ci = parts[k].index, t = fr.T.slice(4 * ci, 4 * ci + 4);
      var c = t[0], s = t[1];
      ctx.setTransform(S * c, -S * s, -S * s, -S * c, OX + S * t[2], OY - S * t[3]);
      ctx.fillStyle = parts[k].colour; ctx.fill(parts[k].path, "evenodd");
      ctx.lineWidth = 1 / S; ctx.strokeStyle = "#282828"; ctx.stroke(parts[k].path);
    }
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    D.traces.forEach(function (j, n) {
      ctx.beginPath(); ctx.strokeStyle = D.trace_colours[n % D.trace_colours.length];
      ctx.lineWidth = 1.5;
      for (i = 0; i <= f; i++) {
        if (D.lock && i === N - 1) break;
        var p = px(D.frames[i].xy[2 * j], D.frames[i].xy[2 * j + 1]);
        if (i === 0) ctx.moveTo(p[0], p[1]); else ctx.lineTo(p[0], p[1]);
      }
      ctx.stroke();
    });
    var rp = Math.max(D.pin_radius * S, 1.5);
    ctx.fillStyle = "#3c3c3c";
    D.pins.forEach(function (j) {
      var p = px(fr.xy[2 * j], fr.xy[2 * j + 1]);
      ctx.beginPath(); ctx.arc(p[0], p[1], rp, 0, 2 * Math.PI); ctx.fill();
    });
    ctx.strokeStyle = "#000"; ctx.lineWidth = 1;
    D.motors.forEach(function (j) {
      var p = px(fr.xy[2 * j], fr.xy[2 * j + 1]), q = 2.2 * rp;
      ctx.strokeRect(p[0] - q, p[1] - q, 2 * q, 2 * q);
    });
    if (fr.down) {
      ctx.fillStyle = "#009600"; ctx.strokeStyle = "#009600"; ctx.lineWidth = 2;
      D.feet.forEach(function (j, n) {
        if (!fr.down[n]) return;
        var p = px(fr.xy[2 * j], fr.xy[2 * j + 1]);
        ctx.beginPath(); ctx.arc(p[0], p[1], 1.3 * rp, 0, 2 * Math.PI); ctx.fill();
        ctx.beginPath(); ctx.moveTo(p[0] - 3 * rp, p[1] + 1.6 * rp);
        ctx.lineTo(p[0] + 3 * rp, p[1] + 1.6 * rp); ctx.stroke();
      });
    }
    var last = D.lock && f === N - 1;
    if (last) {
      ctx.strokeStyle = "#dc0000"; ctx.lineWidth = 3;
      D.lock.joints.forEach(function (name) {
        var j = D.joints.indexOf(name), p = px(fr.xy[2 * j], fr.xy[2 * j + 1]), q = 4 * rp;
        ctx.beginPath(); ctx.moveTo(p[0] - q, p[1] - q); ctx.lineTo(p[0] + q, p[1] + q);
        ctx.moveTo(p[0] - q, p[1] + q); ctx.lineTo(p[0] + q, p[1] - q); ctx.stroke();
      });
    }
    var lh = Math.round(D.font_px * 1.3);
    ctx.font = D.font_px + "px sans-serif"; ctx.textBaseline = "top";
    fr.text.forEach(function (line, r) {
      ctx.fillStyle = (last && r === 2) ? "#dc0000" : "#000";
      ctx.fillText(line, 6, Math.round(lh / 4) + r * lh);
    });
    var y = H - D.footer + Math.round((D.footer - D.font_px) / 2), x = 6;
    ctx.fillStyle = "#000";
    if (D.layers === null) { ctx.fillText(D.note, x, y); }
    else {
      ctx.fillText("layers:", x, y); x += ctx.measureText("layers: ").width;
      for (k = 0; k < D.layers && x < W - 3 * D.font_px; k++) {
        ctx.fillStyle = D.layer_colours[k % D.layer_colours.length];
        ctx.fillRect(x, y, D.font_px, D.font_px);
        ctx.strokeStyle = "#282828"; ctx.lineWidth = 1; ctx.strokeRect(x, y, D.font_px, D.font_px);
        x += D.font_px + 2; ctx.fillStyle = "#000"; ctx.fillText(String(k), x, y);
        x += ctx.measureText(k + " ").width;
      }
    }
    count.textContent = "frame " + (f + 1) + " / " + N;
  }
  var frame = 0, playing = true, t0 = null, dt = 1000 / D.fps;
  function show(f) { frame = f; scrub.value = f; draw(f); }
  function tick(now) {
    if (!playing) return;
    if (t0 === null) t0 = now;
    var hold = (D.lock && frame === N - 1) ? Math.max(dt, 1500) : dt;
    if (now - t0 >= hold) { t0 = now; show((frame + 1) % N); }
    requestAnimationFrame(tick);
  }
  play.addEventListener("click", function () {
    playing = !playing; play.textContent = playing ? "pause" : "play";
    if (playing) { t0 = null; requestAnimationFrame(tick); }
  });
  scrub.addEventListener("input", function () {
    playing = false; play.textContent = "play"; show(parseInt(scrub.value, 10));
  });
  show(0);
  requestAnimationFrame(tick);
})();
</script></body></html>
"""
