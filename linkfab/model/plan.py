"""Plan stage: the reconstruction order of a linkage (which rule places each joint).

Found once per Linkage (cached on it). Every joint is placed by one rule:

- ``fixed``: a joint of a fixed component, x_k = x̄_k;
- ``motor``: a joint of a motor-driven component, x_k = R(λφ)(x̄_k − x̄_j) + x_j;
- ``triangle``: a joint k with two placed joints i, j, where k shares a component with
  i and a component with j: the law of cosines with l̄_ik, l̄_jk and the current l_ij.
  When i, j and k lie on one rigid component (a plate, possibly collinear) the same rule
  is evaluated as the rigid map of that plate (``rigid=True``): it cannot lock and has no
  singularity at t = ±1.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from linkfab.errors import DesignError
from linkfab.model.design import Linkage

RULES = ("fixed", "motor", "triangle")


@dataclass(frozen=True)
class Step:
    """How one joint is placed.

    Attributes:
        joint: index k of the placed joint.
        rule: "fixed", "motor" or "triangle".
        sources: () for fixed; (j,) the motor pivot for motor; (i, j) for triangle.
        sign: λ. Motor: +1 ccw / -1 cw. Triangle: orientation of (i, j, k) in x̄
            (+1 counter-clockwise). Fixed: 0.
        motor: index into `linkage.motors` for the motor rule, else -1.
        rigid: triangle rule within one rigid component (cannot lock).
        via: the component(s) that bind k to its sources.
    """

    joint: int
    rule: str
    sources: tuple[int, ...] = ()
    sign: int = 0
    motor: int = -1
    rigid: bool = False
    via: tuple[str, ...] = ()


@dataclass(frozen=True)
class Plan:
    """The reconstruction order: `steps` in evaluation order, one per joint."""

    joint_names: tuple[str, ...]
    steps: tuple[Step, ...]
    redundant: tuple[tuple[str, int, int], ...] = ()
    """(component, a, b): joint pairs of a component whose distance no rule enforces (an
    over-constrained design); `simulate` checks that they keep their length."""

    @cached_property
    def triangles(self) -> tuple[Step, ...]:
        """The triangle steps that can lock (not rigid), in order."""
        return tuple(s for s in self.steps if s.rule == "triangle" and not s.rigid)

    def rule_counts(self) -> dict[str, int]:
        """How many joints each rule places, with rigid triangles counted apart."""
        out = {"fixed": 0, "motor": 0, "triangle": 0, "rigid": 0}
        for s in self.steps:
            out["rigid" if s.rigid else s.rule] += 1
        return out

    def describe(self, detail: bool = False) -> list[str]:
        """One entry per step in order: "C triangle(A,B)"; with `detail`, also the
        components used and λ: "C triangle(A,B) via j, upper λ=-1"."""
        n = self.joint_names
        out = []
        for s in self.steps:
            src = ",".join(n[i] for i in s.sources)
            text = f"{n[s.joint]} {'rigid' if s.rigid else s.rule}" + (f"({src})" if src else "")
            if detail:
                text += (f" via {', '.join(s.via)}" if s.via else "") + (
                    f" λ={s.sign:+d}" if s.sign else "")
            out.append(text)
        return out


def plan(linkage: Linkage) -> Plan:
    """The reconstruction plan of `linkage` (computed once, then cached on it).

    Raises:
        DesignError: a joint is claimed by two rules (fixed and driven, two motors), or
            some joints cannot be reached by any rule (named in the message).
    """
    cached = linkage.__dict__.get("_plan")
    if cached is None:
        cached = _build(linkage)
        object.__setattr__(linkage, "_plan", cached)
    return cached


def _build(lk: Linkage) -> Plan:
    src = lk.source
    names = lk.joint_names
    x = lk.initial
    idx = {n: i for i, n in enumerate(names)}
    comps = [c for c in lk.components.values()]
    members = [[idx[j] for j in c.joints] for c in comps]
    comp_of: dict[int, list[int]] = {i: [] for i in range(len(names))}
    for ci, c in enumerate(comps):
        for j in c.joints:
            comp_of[idx[j]].append(ci)

    steps: list[Step] = []
    owner: dict[int, str] = {}
    for c in comps:
        if c.fixed:
            for j in c.joints:
                k = idx[j]
                if k not in owner:
                    owner[k] = f"fixed component '{c.name}'"
                    steps.append(Step(k, "fixed", via=(c.name,)))
    for mi, m in enumerate(lk.motors):
        pivot = idx[m.joint]
        for j in lk.components[m.drives].joints:
            k = idx[j]
            if k == pivot:
                continue
            if k in owner:
                raise DesignError(
                    f"{src}: joint '{j}' is on {owner[k]} and on component '{m.drives}' "
                    f"driven by the motor on '{m.joint}'"
                )
            owner[k] = f"component '{m.drives}' driven by the motor on '{m.joint}'"
            steps.append(Step(k, "motor", (pivot,), m.sign, mi, via=(m.drives,)))

    known = set(owner)
    while len(known) < len(names):
        step = _next_step(x, comps, members, comp_of, known, len(names))
        if step is None:
            missing = [names[k] for k in range(len(names)) if k not in known]
            why = _coincident_sources(x, members, comp_of, known, names)
            raise DesignError(
                f"{src}: "
                + (why + ", so " if why else "")
                + "the rules cannot reach joint(s) "
                + ", ".join(f"'{m}'" for m in missing)
                + " (each needs two placed joints it shares components with,"
                " or a motor/fixed component)"
            )
        steps.append(step)
        known.add(step.joint)
    return Plan(names, tuple(steps), _redundant(lk, steps, idx))


def _redundant(lk: Linkage, steps: list[Step], idx: dict[str, int]) -> tuple:
    """Pairs of joints on one component whose distance the plan does not enforce."""
    group: dict[int, tuple] = {}  # joints moved together by one rigid map
    enforced: set[tuple[int, int]] = set()
    for s in steps:
        if s.rule == "fixed":
            group[s.joint] = ("frame",)
        elif s.rule == "motor":
            group[s.joint] = ("motor", s.motor)
            enforced.add(tuple(sorted((s.joint, s.sources[0]))))
        else:
            i, j = s.sources
            enforced.add(tuple(sorted((i, s.joint))))
            enforced.add(tuple(sorted((j, s.joint))))
            if s.rigid:
                group[s.joint] = ("rigid", i, j)
    out = []
    for c in lk.components.values():
        ks = [idx[j] for j in c.joints]
        for a_, a in enumerate(ks):
            for b in ks[a_ + 1 :]:
                pair = tuple(sorted((a, b)))
                if pair in enforced or (a in group and group.get(a) == group.get(b)):
                    continue
                out.append((c.name, pair[0], pair[1]))
    return tuple(out)


def _next_step(x, comps, members, comp_of, known, nj) -> Step | None:
    """The next joint to place: a rigid placement if any exists, else the triangle whose
    initial configuration is farthest from singular (largest 1 − |t|)."""
    best: tuple[float, Step] | None = None
    for k in range(nj):
        if k in known:
            continue
        # rigid: two placed joints on one component with k
        for ci in comp_of[k]:
            ks = [j for j in members[ci] if j in known]
            if len(ks) >= 2:
                i, j = _farthest_pair(x, ks)
                return Step(k, "triangle", (i, j), 0, rigid=True, via=(comps[ci].name,))
        # triangle: k shares c1 with i and c2 with j
        for a, c1 in enumerate(comp_of[k]):
            for c2 in comp_of[k][a + 1 :]:
                for i in (j for j in members[c1] if j in known):
                    for j in (j for j in members[c2] if j in known):
                        if i == j:
                            continue
                        score = _initial_margin(x, i, j, k)
                        if score is None:
                            continue
                        if best is None or score > best[0] + 1e-12:
                            names = (comps[c1].name, comps[c2].name)
                            best = (score, Step(k, "triangle", (i, j), _orientation(x, i, j, k),
                                                via=names))
    return None if best is None else best[1]


def _coincident_sources(x, members, comp_of, known, names) -> str:
    """Why an unplaced joint has two placed neighbours and still no triangle: the two sit
    at one point in x̄ (a crank pin put on a rocker's pivot), so no triangle is defined.
    "" when no such pair exists."""
    for k in range(len(names)):
        if k in known:
            continue
        for a, c1 in enumerate(comp_of[k]):
            for c2 in comp_of[k][a + 1 :]:
                for i in (j for j in members[c1] if j in known):
                    for j in (j for j in members[c2] if j in known):
                        if i != j and np.linalg.norm(x[j] - x[i]) < 1e-12:
                            p = ", ".join(f"{float(v):g}" for v in x[i])
                            return (f"joints '{names[i]}' and '{names[j]}' coincide at ({p}) "
                                    f"(joint '{names[k]}' is placed from both, and two joints "
                                    "at one point define no triangle)")
    return ""


def _farthest_pair(x: np.ndarray, ks: list[int]) -> tuple[int, int]:
    p = x[ks]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    a, b = np.unravel_index(np.argmax(d), d.shape)
    return ks[min(a, b)], ks[max(a, b)]


def _initial_margin(x: np.ndarray, i: int, j: int, k: int) -> float | None:
    lij = np.linalg.norm(x[j] - x[i])
    lik = np.linalg.norm(x[k] - x[i])
    ljk = np.linalg.norm(x[k] - x[j])
    if lij < 1e-12 or lik < 1e-12:
        return None
    t = (lij**2 + lik**2 - ljk**2) / (2 * lij * lik)
    return 1.0 - abs(float(t))


def _orientation(x: np.ndarray, i: int, j: int, k: int) -> int:
    d, e = x[j] - x[i], x[k] - x[i]
    return 1 if d[0] * e[1] - d[1] * e[0] >= 0 else -1
