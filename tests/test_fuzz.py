"""Property-based fuzzing of the command line with mutated bundled designs.

Each example takes a design from designs/*.toml, mutates it (extreme numbers, wrong
types, long, empty or unicode names, deep nesting, dropped keys, joints duplicated into
components, coincident joints, odd motion profiles, motors and fabrication numbers),
writes it as TOML and runs `linkfab simulate`, `linkfab layers` or `linkfab build
--no-check` on it in a subprocess. For every example:

- the exit code is 0, 1 or 2 (never 3, the internal error, nor a crash by a signal);
- a failure prints exactly one `linkfab:` line on stderr and nothing else (no
  traceback, no warning), and a refusal (exit 2) names the design file;
- no file appears outside the `-o` folder (the design's folder, the working folder and
  TMPDIR are unchanged), and a failed build leaves no `-o` folder;
- as a guard against hangs and bloat, not a timing: each run ends within 30 s and under
  2 GB of address space (RLIMIT_AS; running out of memory is a failure too).

CI runs LINKFAB_FUZZ_EXAMPLES=20 examples (default) from a fixed seed; a longer local
run: ``LINKFAB_FUZZ_EXAMPLES=400 .venv/bin/pytest tests/test_fuzz.py`` (add
LINKFAB_FUZZ_SEED=N for other examples than CI's).
"""

from __future__ import annotations

import copy
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, seed, settings
from hypothesis import strategies as st

import linkfab

# Hypothesis keeps its caches (unicode tables) out of the checkout (read when first used).
os.environ.setdefault("HYPOTHESIS_STORAGE_DIRECTORY",
                      str(Path(tempfile.gettempdir()) / f"linkfab-hypothesis-{os.getuid()}"))
ROOT = Path(__file__).resolve().parents[1]
DESIGNS = {p.stem: tomllib.loads(p.read_text(encoding="utf-8"))
           for p in sorted((ROOT / "designs").glob("*.toml"))}
EXAMPLES = int(os.environ.get("LINKFAB_FUZZ_EXAMPLES", "20"))
SEED = os.environ.get("LINKFAB_FUZZ_SEED")
LONG = EXAMPLES > 40
TIMEOUT = 30.0  # s per command
MEMORY = 2 << 30  # bytes of address space per command
# The three-leg strandbeest's layering alone takes about 10 s: in CI's short run it is
# simulated only, in a long run it is layered and built too.
HEAVY = () if LONG else ("strandbeest-3leg",)

class _Nest:
    """An empty array nested `depth` deep (written without recursion)."""

    def __init__(self, depth: int):
        self.depth = depth


# -- a tiny TOML writer (inline tables; tomllib reads back the same structure) ----------

_BARE = set("ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789_-")


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(k: str) -> str:
    return k if k and set(k) <= _BARE else _string(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)  # repr: inf, -inf, 1e+308, -0.0
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, _Nest):
        return "[" * v.depth + "]" * v.depth
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_text(doc: dict) -> str:
    return "".join(f"{_key(k)} = {_value(v)}\n" for k, v in doc.items())


def test_the_writer_round_trips():
    for doc in DESIGNS.values():
        assert tomllib.loads(toml_text(doc)) == doc
    odd = {"": [1e308, -0.0, 10**400, "é\x7f\"\\\n", {"ä b": [[[]]], "t": True}]}
    text = toml_text(odd)
    back = tomllib.loads(text)
    assert back[""][4] == odd[""][4] and back[""][2] == 10**400


# -- mutations ------------------------------------------------------------------------------

EXTREMES = [0, -1, 1, 2, 0.0, -0.0, 0.5, 1e-9, 1e-300, -1e-300, 5e-324, 1e5, 100001.0,
            1e308, -1e308, 2**31, 2**63, -(2**63), 2**64, 10**400, -(10**400),
            math.inf, -math.inf, math.nan, 360, 100_000, 100_001]
names = st.one_of(
    st.sampled_from(["", " ", "A" * 64, "A" * 65, "é", "Ω-1", "a b", "a.b", "../x", "con",
                     "-", "_", "0", "O", "ground", "crank", "x" * 300, "\t", "日本語",
                     "a/b", "A\x00", "🦿", "a\nb", "\x1eT", "x\u2028y", "\x85", "\r"]),
    st.text(max_size=12),
    st.text(alphabet="ABCxyz09_-", min_size=1, max_size=8),
)
wrong_types = st.one_of(
    st.text(max_size=10), st.booleans(), st.just([]), st.just({}),
    st.lists(st.integers(-3, 3), max_size=4),
    st.dictionaries(st.text("abc", min_size=1, max_size=3), st.integers(), max_size=2),
    st.integers(1, 1200).map(_Nest),
    st.sampled_from(EXTREMES),
)
numbers = st.one_of(
    st.sampled_from(EXTREMES),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(10**6), 10**6),
)



def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every path (keys and indices) into `node`, tables and arrays included."""
    out = [prefix] if prefix else []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list) and len(node) <= 40:
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    elif isinstance(node, list):
        out += [prefix + (i,) for i in (0, len(node) // 2, len(node) - 1)]
    return out


def _parent(doc: dict, path: tuple) -> Any:
    node = doc
    for p in path[:-1]:
        node = node[p]
    return node


def _set(doc: dict, path: tuple, value: Any) -> None:
    _parent(doc, path)[path[-1]] = value


def op_value(draw, doc):
    """Any value (or table, or array) replaced by an extreme number or a wrong type."""
    paths = _paths(doc)
    if paths:
        _set(doc, draw(st.sampled_from(paths)), draw(st.one_of(st.sampled_from(EXTREMES),
                                                               wrong_types)))


def op_drop(draw, doc):
    """A key dropped (or an array element)."""
    paths = _paths(doc)
    if paths:
        path = draw(st.sampled_from(paths))
        del _parent(doc, path)[path[-1]]


def op_unknown_key(draw, doc):
    tables = [()] + [p for p in _paths(doc) if isinstance(_get(doc, p), dict)]
    t = _get(doc, draw(st.sampled_from(tables)))
    t[draw(names)] = draw(st.one_of(numbers, wrong_types))


def _get(doc, path):
    node = doc
    for p in path:
        node = node[p]
    return node


def _rename_refs(doc: dict, old: str, new: str, joint: bool) -> None:
    for c in _tables(doc.get("components")):
        if joint and isinstance(c.get("joints"), list):
            c["joints"] = [new if j == old else j for j in c["joints"]]
    for m in doc.get("motors", []) if isinstance(doc.get("motors"), list) else []:
        if isinstance(m, dict):
            key = "joint" if joint else "drives"
            if m.get(key) == old:
                m[key] = new
    motion = doc.get("motion")
    if joint and isinstance(motion, dict) and isinstance(motion.get("trace"), list):
        motion["trace"] = [new if t == old else t for t in motion["trace"]]


def _tables(x) -> list[dict]:
    return [v for v in x.values() if isinstance(v, dict)] if isinstance(x, dict) else []


def _rename(draw, doc, table: str, joint: bool):
    t = doc.get(table)
    if not isinstance(t, dict) or not t:
        return
    old = draw(st.sampled_from(sorted(t)))
    new = draw(names)
    doc[table] = {(new if k == old else k): v for k, v in t.items()}
    if draw(st.booleans()) or new in t:  # usually keep the design consistent
        _rename_refs(doc, old, new, joint)


def op_rename_joint(draw, doc):
    _rename(draw, doc, "joints", True)


def op_rename_component(draw, doc):
    _rename(draw, doc, "components", False)


def op_duplicate_joint(draw, doc):
    """A joint listed twice in a component, or added to another component (a plate)."""
    comps = [c for c in _tables(doc.get("components")) if isinstance(c.get("joints"), list)]
    joints = doc.get("joints")
    if not comps or not isinstance(joints, dict) or not joints:
        return
    c = draw(st.sampled_from(comps))
    j = draw(st.sampled_from(c["joints"] or sorted(joints)) if draw(st.booleans())
             else st.sampled_from(sorted(joints)))
    c["joints"] = c["joints"] + [j] * draw(st.integers(1, 3))


def op_move_joint(draw, doc):
    """A joint placed on another (a crank pin on the rocker pivot), or beside it."""
    joints = doc.get("joints")
    if not isinstance(joints, dict) or len(joints) < 2:
        return
    a, b = draw(st.lists(st.sampled_from(sorted(joints)), min_size=2, max_size=2, unique=True))
    pb = joints[b]
    if not (isinstance(pb, list) and len(pb) == 2 and all(isinstance(v, float) for v in pb)):
        return
    eps = draw(st.sampled_from([0.0, 0.0, 1e-12, 1e-6, 0.01, 0.5, 3.0]))
    joints[a] = [pb[0] + eps, pb[1]]


def op_scale(draw, doc):
    """All coordinates scaled (parts tiny or huge relative to bar_width), or one joint
    moved far."""
    joints = doc.get("joints")
    if not isinstance(joints, dict):
        return
    f = draw(st.sampled_from([1e-9, 1e-4, 0.01, 0.1, 10.0, 100.0, 1000.0, 1e4, 1e6]))
    one = draw(st.sampled_from([None, *sorted(joints)]))
    for k, v in joints.items():
        if (one is None or k == one) and isinstance(v, list) and all(
                isinstance(c, float) for c in v):
            joints[k] = [c * f for c in v]


def op_motion(draw, doc):
    m = doc.setdefault("motion", {})
    if not isinstance(m, dict):
        return
    what = draw(st.sampled_from(["samples", "angles", "both", "trace"]))
    if what in ("samples", "both"):
        m["samples"] = draw(st.one_of(st.sampled_from(
            [0, 1, 2, 3, 4, 7, 360, 99_999, 100_000, 100_001, 2**63, -5, 1.5]), numbers))
        if what == "samples":
            m.pop("angles", None)
    if what in ("angles", "both"):
        m["angles"] = draw(st.one_of(
            st.lists(numbers, min_size=0, max_size=30),
            st.lists(st.floats(-720, 720), min_size=1, max_size=60),
            st.integers(1, 5).map(lambda k: [0.0, 360.0 / k] * k),
            st.just([0.0] * 50),
        ))
        if what == "both" and draw(st.booleans()):
            m["samples"] = len(m["angles"])
    if what == "trace":
        js = sorted(doc["joints"]) if isinstance(doc.get("joints"), dict) else []
        m["trace"] = draw(st.lists(st.sampled_from(js) if js else names, max_size=4)
                          | st.lists(names, max_size=3))


def op_motor(draw, doc):
    motors = doc.get("motors")
    if not isinstance(motors, list) or not motors or not isinstance(motors[0], dict):
        return
    m = draw(st.sampled_from([x for x in motors if isinstance(x, dict)]))
    key = draw(st.sampled_from(["phase", "speed", "direction", "joint", "drives", "add",
                                "remove"]))
    if key == "phase":
        m["phase"] = draw(numbers)
    elif key == "speed":
        m["speed"] = draw(st.sampled_from([0, 1, -1, 2, 3, 1000, 1001, 0.5, 1e-9, -2.0]) | numbers)
    elif key == "direction":
        m["direction"] = draw(st.sampled_from(["ccw", "cw", "CW", "", 1]) | names)
    elif key == "joint":
        js = sorted(doc["joints"]) if isinstance(doc.get("joints"), dict) else ["X"]
        m["joint"] = draw(st.sampled_from(js) | names)
    elif key == "drives":
        cs = sorted(doc["components"]) if isinstance(doc.get("components"), dict) else ["X"]
        m["drives"] = draw(st.sampled_from(cs) | names)
    elif key == "add":
        motors.append(copy.deepcopy(m))
    else:
        motors.remove(m)


def op_fabrication(draw, doc):
    f = doc.setdefault("fabrication", {})
    if not isinstance(f, dict):
        return
    ranges = {"thickness": (0.1, 100.0), "bar_width": (0.5, 1000.0),
              "pin_diameter": (0.5, 100.0), "clearance": (-10.0, 10.0),
              "layer_gap": (0.0, 100.0), "kerf": (0.0, 5.0)}
    for _ in range(draw(st.integers(1, 4))):
        k = draw(st.sampled_from([*sorted(ranges), "process"]))
        if k == "process":
            f[k] = draw(st.sampled_from(["laser", "fdm", "Laser", "", "cnc"]))
            continue
        lo, hi = ranges[k]
        f[k] = draw(st.one_of(
            st.sampled_from([lo, hi, lo - 1e-9, hi * (1 + 1e-9), lo + 1e-9, hi - 1e-9]),
            st.floats(lo, hi), numbers))


def op_fab_relative(draw, doc):
    """Fabrication numbers at the edge of each other: a bar barely wider than its holes,
    a kerf as wide as a hole, a pin as thick as the bars, a huge bar on short links."""
    f = doc.setdefault("fabrication", {})
    if not isinstance(f, dict):
        return
    pin, clr = draw(st.sampled_from([0.5, 3.0, 6.0, 20.0])), draw(st.sampled_from([-0.4, 0.0, 0.2]))
    hole = pin + clr
    eps = draw(st.sampled_from([0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.1, 1.0]))
    f.update(pin_diameter=pin, clearance=clr)
    what = draw(st.sampled_from(["rim", "kerf", "wide", "layer_gap"]))
    if what == "rim":
        f["bar_width"] = hole + eps
    elif what == "kerf":
        f.update(process="laser", bar_width=hole + 4.0,
                 kerf=min(5.0, draw(st.sampled_from([hole, 0.75 * hole, hole / 2])) + eps))
    elif what == "wide":
        f["bar_width"] = draw(st.sampled_from([100.0, 500.0, 1000.0]))
    else:
        f.update(bar_width=hole + 4.0, layer_gap=draw(st.sampled_from([0.0, 100.0, eps])),
                 thickness=draw(st.sampled_from([0.1, 100.0, 3.0])))


def op_layer(draw, doc):
    comps = _tables(doc.get("components"))
    if comps:
        c = draw(st.sampled_from(comps))
        c["layer"] = draw(st.sampled_from([0, 1, 2, 7, 50, 199, 499, 500, 10**6, 2**63, 2**64,
                                           -1, 1.0, "1"]))


def op_fixed(draw, doc):
    comps = _tables(doc.get("components"))
    if comps:
        c = draw(st.sampled_from(comps))
        c["fixed"] = draw(st.sampled_from([True, False, "true", 1]))


def op_new_component(draw, doc):
    comps, joints = doc.get("components"), doc.get("joints")
    if isinstance(comps, dict) and isinstance(joints, dict) and joints:
        js = draw(st.lists(st.sampled_from(sorted(joints)), min_size=0, max_size=5))
        comps[draw(names)] = {"joints": js}


def op_mild(draw, doc):
    """A change that usually keeps the design valid: a number of the fabrication table
    within its range, a sample count, a phase or speed, one joint nudged."""
    what = draw(st.sampled_from(["fab", "samples", "phase", "speed", "nudge"]))
    f = doc.get("fabrication", {}) if isinstance(doc.get("fabrication", {}), dict) else {}
    m = doc.get("motion", {}) if isinstance(doc.get("motion", {}), dict) else {}
    motors = [x for x in doc.get("motors", []) if isinstance(x, dict)] if isinstance(
        doc.get("motors"), list) else []
    joints = doc.get("joints") if isinstance(doc.get("joints"), dict) else {}
    if what == "fab":
        k, lo, hi = draw(st.sampled_from([("thickness", 0.1, 100.0), ("bar_width", 3.3, 1000.0),
                                          ("pin_diameter", 0.5, 7.0), ("clearance", -1.0, 2.0),
                                          ("layer_gap", 0.0, 100.0), ("kerf", 0.0, 5.0)]))
        f[k] = draw(st.sampled_from([lo, hi]) | st.floats(lo, hi))
        doc["fabrication"] = f
    elif what == "samples" and "angles" not in m:
        m["samples"] = draw(st.sampled_from([1, 2, 3, 4, 5, 1000, 100_000]) | st.integers(1, 2000))
        doc["motion"] = m
    elif what == "phase" and motors:
        draw(st.sampled_from(motors))["phase"] = draw(
            st.sampled_from([-1e15, 1e20, 359.999999, -90.0]) | st.floats(-1e6, 1e6))
    elif what == "speed" and motors:
        draw(st.sampled_from(motors))["speed"] = draw(st.sampled_from([1, 2, 3, 5, -1, -2, -4]))
    elif joints:
        k = draw(st.sampled_from(sorted(joints)))
        if isinstance(joints[k], list) and len(joints[k]) == 2:
            joints[k] = [joints[k][0] + draw(st.floats(-30, 30)), joints[k][1]]


OPS = [op_mild] * 6 + [op_move_joint, op_scale] * 2 + [
    op_value, op_drop, op_unknown_key, op_rename_joint, op_rename_component,
    op_duplicate_joint, op_motion, op_motor, op_fabrication, op_fab_relative, op_fab_relative,
    op_layer, op_fixed, op_new_component]
# the layering and the parts read layers, fabrication numbers and the shape of the parts
VERIFY_OPS = OPS + [op_layer, op_layer, op_fab_relative, op_fab_relative, op_duplicate_joint,
                    op_new_component, op_motion]
COMMANDS = ["simulate"] * 6 + ["layers"] * 2 + ["build"] * 2  # build: 20 % of examples


def _reduce_samples(draw, doc):
    """Fewer samples for the slower commands (a mutation may still set many)."""
    m = doc.get("motion")
    if not isinstance(m, dict):
        return
    if isinstance(m.get("angles"), list):
        step = draw(st.sampled_from([2, 4, 8]))
        m["angles"] = m["angles"][::step]
    elif "samples" in m:
        m["samples"] = draw(st.sampled_from([1, 2, 3, 12, 36, 72]))


@st.composite
def examples(draw):
    command = draw(st.sampled_from(COMMANDS))
    pool = [n for n in DESIGNS if command == "simulate" or n not in HEAVY]
    name = draw(st.sampled_from(pool))
    doc = copy.deepcopy(DESIGNS[name])
    if command != "simulate":
        _reduce_samples(draw, doc)
    for _ in range(draw(st.integers(1, 3))):
        draw(st.sampled_from(OPS if command == "simulate" else VERIFY_OPS))(draw, doc)
    text = toml_text(doc)
    if draw(st.integers(0, 9)) == 9:  # text-level damage (1 in 10): a line cut or repeated
        lines = text.splitlines(keepends=True)
        i = draw(st.integers(0, len(lines) - 1))
        text = "".join(lines[:i] + lines[i:i + 1] * draw(st.integers(0, 2)) + lines[i + 1:])
    return name, command, text


# -- running one example ------------------------------------------------------------------


def _limits() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def _listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def run_example(name: str, command: str, text: str) -> tuple[int, str]:
    """Run `command` on design `text`, assert the properties; (exit code, stderr)."""
    base = Path(tempfile.mkdtemp(prefix="linkfab-fuzz-"))
    try:
        work, tmp = base / "work", base / "tmp"
        work.mkdir()
        tmp.mkdir()
        design = base / f"{name}.toml"
        design.write_text(text, encoding="utf-8")
        out = base / "out"
        args = [sys.executable, "-m", "linkfab.cli", command, str(design)]
        if command == "build":
            args += ["-o", str(out), "--no-check"]
        before = _listing(base)
        env = {**os.environ, "TMPDIR": str(tmp)}
        try:
            r = subprocess.run(args, cwd=work, env=env, capture_output=True, text=True,
                               timeout=TIMEOUT, preexec_fn=_limits, check=False)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{command} did not end within {TIMEOUT:g} s on:\n{text}")
        event(f"{command}: exit {r.returncode}")
        what = f"{command} {name} -> exit {r.returncode}\nstderr: {r.stderr}\ndesign:\n{text}"
        assert r.returncode in (0, 1, 2), what
        assert "Traceback" not in r.stderr and "out of memory" not in r.stderr, what
        lines = r.stderr.splitlines()
        if r.returncode:
            assert len(lines) == 1 and lines[0].startswith("linkfab: "), what
            if r.returncode == 2 and not any(o in lines[0] for o in ("--sheet", "--bed")):
                assert str(design) in lines[0], what  # a refusal names the file
        else:
            assert not lines, what
        after = _listing(base)
        made = {p for p in after - before if not (p == "out" or p.startswith("out/"))}
        assert not made and before <= after, f"files outside -o: {sorted(made)}\n{what}"
        assert (out.exists()) == (command == "build" and r.returncode == 0), what
    finally:
        shutil.rmtree(base, ignore_errors=True)
    peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    assert peak < MEMORY, f"a command used {peak / 2**30:.2f} GB"
    return r.returncode, r.stderr


_settings = settings(
    max_examples=EXAMPLES, deadline=None, database=None, derandomize=SEED is None,
    suppress_health_check=list(HealthCheck), print_blob=True,
)


@_settings
@given(examples())
def test_mutated_designs_never_crash(example):
    run_example(*example)


if SEED is not None:
    test_mutated_designs_never_crash = seed(int(SEED))(test_mutated_designs_never_crash)


# -- what the fuzzing found, kept as examples -------------------------------------------------

JANSEN = (ROOT / "designs" / "jansen-leg.toml").read_text(encoding="utf-8")


def _cli(capsys, *args) -> tuple[int, str]:
    from linkfab.cli import main

    rc = main([str(a) for a in args])
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.splitlines()) <= 1, err
    return rc, err


def _design(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "d.toml"
    p.write_text(text, encoding="utf-8")
    return p


@pytest.mark.parametrize("name", ["a\\nb", "\\u001eT", "x\\u2028y"])
def test_a_name_with_a_line_break_is_refused_on_one_line(tmp_path, capsys, name):
    d = _design(tmp_path, JANSEN.replace("G = [", f'"{name}" = [').replace('"G"]', f'"{name}"]'))
    rc, err = _cli(capsys, "simulate", d)
    assert rc == 2 and err.startswith(f"linkfab: error: {d}: joint '") and "names may" in err


@pytest.mark.parametrize("layer", ["500", str(10**6), str(2**64)])
def test_a_pinned_layer_above_the_highest_is_refused(tmp_path, capsys, layer):
    d = _design(tmp_path, JANSEN.replace('joints = ["A", "C"]', f'joints = ["A", "C"]\nlayer = {layer}'))
    rc, err = _cli(capsys, "layers", d)
    assert rc == 2 and "component 'j': layer = " in err and "highest layer 499" in err


def test_a_crank_pin_on_the_rocker_pivot_is_named_as_the_coincidence(tmp_path, capsys):
    d = _design(tmp_path, JANSEN.replace("A = [15.000000, 0.000000]", "A = [-38.0, -7.8]"))
    rc, err = _cli(capsys, "simulate", d)
    assert rc == 2 and f"{d}: joints 'A' and 'B' coincide at (-38, -7.8)" in err
    assert "cannot reach joint(s) 'C'" in err


def test_a_rim_too_thin_to_cut_is_refused(tmp_path, capsys):
    # OCCT split such parts ("holes split a part into pieces", without the file)
    d = _design(tmp_path, JANSEN + "\n[fabrication]\nbar_width = 3.2000001\n")
    rc, err = _cli(capsys, "build", d, "-o", tmp_path / "out", "--no-check")
    assert rc == 2 and f"{d}: [fabrication] bar_width 3.2 leaves" in err and "0.5 mm" in err


def test_holes_that_split_a_part_name_the_part():
    from linkfab.fabrication import parts as P

    hole = P.Hole((15.0, 0.0), 10.0, "pin", "M")
    prof = P.Profile.around(np.array([[0.0, 0.0], [30.0, 0.0]]), 4.0, [hole], "x.toml: part 'p'")
    with pytest.raises(linkfab.DesignError, match=r"^x.toml: part 'p': the holes split"):
        prof.face()


def test_a_kerf_that_closes_a_hole_names_the_file_and_the_part(tmp_path, capsys):
    d = _design(tmp_path, JANSEN.replace("samples = 360", "samples = 12"))
    rc, err = _cli(capsys, "build", d, "-o", tmp_path / "out", "--no-check", "--kerf", "3.3")
    assert rc == 2 and f"{d}: component 'ground': a kerf of 3.3 mm closes the hole" in err
    bad = _design(tmp_path, JANSEN + '\n[fabrication]\nkerf = 2.5\n[drive]\nmotor = "n20"\n')
    rc, err = _cli(capsys, "simulate", bad)  # the N20's D flat is 1.05 mm from the axis
    assert rc == 2 and "[fabrication] kerf = 2.5 closes the flat of the motor-shaft hole" in err


def test_more_verification_work_than_the_limits_is_refused_up_front(tmp_path, capsys):
    text = (ROOT / "designs" / "strandbeest-3leg.toml").read_text(encoding="utf-8")
    d = _design(tmp_path, text.replace("samples = 360", "samples = 100000"))
    assert _cli(capsys, "simulate", d)[0] == 0  # the simulation alone allows 100 000
    rc, err = _cli(capsys, "layers", d)
    assert rc == 2 and "100000 samples are too many for the layering" in err
    assert "at most 10 million are allowed" in err and "[motion] samples" in err
    rc, err = _cli(capsys, "check", d)
    assert rc == 2 and "100000 poses are too many for the interference check" in err
    assert "--poses" in err


def _chain(links: int, samples: int) -> str:
    """A chain of four-bars on one frame: a crank-rocker, then parallelograms, each
    driven by the rocker before it (2·links + 2 joints, as many components)."""
    d, r, L, R = 95.0, 10.0, 100.0, 30.0
    P = [(i * d, 0.0) for i in range(links + 1)]
    D = d - r
    a = (L * L - R * R + D * D) / (2 * D)
    A1 = (r + a, math.sqrt(L * L - a * a))
    A = [(r, 0.0)] + [(p[0] + A1[0] - d, A1[1]) for p in P[1:]]
    out = ["format = 1", 'name = "chain"', "[joints]"]
    out += [f"P{i} = [{x!r}, {y!r}]" for i, (x, y) in enumerate(P)]
    out += [f"A{i} = [{x!r}, {y!r}]" for i, (x, y) in enumerate(A)]
    out += ["[components.frame]", "joints = [" + ", ".join(f'"P{i}"' for i in range(links + 1))
            + "]", "fixed = true"]
    for i in range(links + 1):
        out += [f"[components.r{i}]", f'joints = ["P{i}", "A{i}"]']
    for i in range(links):
        out += [f"[components.c{i}]", f'joints = ["A{i}", "A{i + 1}"]']
    out += ["[[motors]]", 'joint = "P0"', 'drives = "r0"', "[motion]", f"samples = {samples}"]
    return "\n".join(out) + "\n"


def test_a_chain_of_200_joints_is_layered():
    # every pair of its 200 parts and 200 pins was swept at every sample (100 s, 6 GB at
    # 360 samples); now only the pairs that come near each other are
    lk = linkfab.loads(_chain(99, 36))
    assert len(lk.joint_names) == 200 == len(lk.components)
    lay = linkfab.assign_layers(lk)
    assert lay.count == 4 and lay.min_clearance.value > 0
