"""Build the bundled machines and print what the issue asks to measure (issue #12): the
build time per stage, the layers of each module, the least clearance over the cycle, the
gait and the part count; and, for comparison, the loose three-module strandbeest
(designs/strandbeest-3leg.toml) built as one design.

    .venv/bin/python tests/bench/bench_machine.py [MACHINE...] [--no-3leg]

Target (2-core machine, machine file to all files, CAD kernel import included): the
strandbeest machine under 60 s with its 3D check. Wall-clock times: run on a quiet
machine.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

t_import = time.perf_counter()
from linkfab.pipeline.machine import build_machine, pivot_lines
from linkfab.pipeline.progress import timings_text

t_import = time.perf_counter() - t_import
DEFAULT = [ROOT / "designs" / "machines" / "strandbeest-6leg.toml",
           ROOT / "designs" / "machines" / "klann-4leg.toml"]


def machine(path: Path) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = build_machine(path, Path(d) / "out", progress=False)
        wall = time.perf_counter() - t0
    v, m = res.verified, res.report["machine"]
    print(f"\n== {m['name']} ({path.relative_to(ROOT)})")
    print(f"build: {wall:.1f} s wall (design file to every file)")
    print(timings_text(res.timings))
    print(f"modules {m['modules']}, legs {m['legs']}, feet {m['feet']}, motors {m['motors']}; "
          f"{m['layers']} layers, stack {m['stack_height_mm']:.1f} mm "
          f"({m['height_mm']:.1f} mm with the motor and the bolts' ends)")
    for st in m["stack"]:
        print(f"  module {st['module']}: phase {st['phase_deg']:5.1f}°"
              f"{' pair' if st['mirror'] else ' leg '}: {st['layers']} layers "
              f"(machine {st['machine_layers'][0]}–{st['machine_layers'][1]}), {st['proof']}; "
              f"least 2D clearance on a layer {st['min_clearance_mm']:.3f} mm "
              f"(continuous ≥ {st['clearance_bound_mm']:.3f} mm)")
    print(f"posts in the frame {m['post_side']} each module: {len(m['posts'])}; through-axles "
          f"{len(m['axles'])}; standoffs {m['standoffs']}")
    print("fixed pivots:")
    print("\n".join(pivot_lines(m["pivots"])))
    kinds: dict[str, int] = {}
    for p in v.parts:
        kinds[p.kind] = kinds.get(p.kind, 0) + 1
    print(f"parts: {m['parts']} ({', '.join(f'{n} {k}' for k, n in sorted(kinds.items()))}) "
          f"+ {m['hardware_solids']} bolt heads and nuts; sheets {len(v.sheets)}")
    rep = v.interference
    print(f"3D check: {len(rep.parts)} bodies, {len(rep.pairs)} pairs x {len(rep.samples)} "
          f"poses in {rep.seconds:.1f} s ({rep.exact_tests} exact tests); {rep.note}")
    for what, key in (("any two parts", "least_clearance"),
                      ("parts that move against each other", "least_moving_clearance")):
        t = m[key]
        print(f"  least clearance, {what}: {t['clearance']:.4f} mm ({t['a']} / {t['b']}, "
              f"sample {t['sample']}, {t['method']})")
    legs = [p for p in rep.pairs if p.relation == "free" and p.method != "static"
            and not {p.a, p.b} & {"motor"} and all(
                not n.startswith(("shaft-", "journal-", "frame")) for n in (p.a, p.b))]
    t = min(legs, key=lambda p: p.clearance)
    print(f"  least clearance between moving parts of the legs and their hardware: "
          f"{t.clearance:.4f} mm ({t.a} / {t.b}, sample {t.sample})")
    g = m["gait"]
    print(f"gait: stride {g['stride_mm']:.2f} mm, step height {g['step_height_mm']:.2f} mm, "
          f"{g['min_feet_in_contact']} or more feet on the ground, contact "
          f"{g['contact_fraction']:.0%} of the cycle per foot, body height varies "
          f"{g['body_height_variation_mm']:.2f} mm, pitch {g['pitch_variation_deg']:.2f}°, "
          f"{'stable' if g['stable'] else 'statically unstable (fewer than 3 feet down)'}")
    return wall


def loose_strandbeest() -> None:
    import linkfab.pipeline.build as B

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        res = B.build(ROOT / "designs" / "strandbeest-3leg.toml", Path(d) / "o", progress=False)
        wall = time.perf_counter() - t0
    lay = res.layering
    fab = res.linkage.fabrication
    print(f"\n== for comparison: designs/strandbeest-3leg.toml as one design: {wall:.1f} s "
          f"(layering {res.timings['layering']:.1f} s), {lay.count} layers, "
          f"{lay.count * (fab.thickness + fab.layer_gap) - fab.layer_gap:.1f} mm, "
          f"{len(res.parts)} parts, {len(res.linkage.motors)} motor shafts")


def main(argv: list[str]) -> None:
    paths = [Path(a).resolve() for a in argv if not a.startswith("--")] or DEFAULT
    print(f"import linkfab.pipeline.machine: {t_import:.3f} s")
    for p in paths:
        machine(p)
    if "--no-3leg" not in argv:
        loose_strandbeest()


if __name__ == "__main__":
    main(sys.argv[1:])
