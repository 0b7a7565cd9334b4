"""Helpers shared by the command modules."""

from __future__ import annotations

from pathlib import Path

from linkfab.errors import LinkfabError
from linkfab.model.design import Linkage, load
from linkfab.model.machine import Machine, is_machine, load_machine


def refuse_samples_on_profile(lk: Linkage, samples: int | None) -> None:
    """`--samples` makes a uniform profile; a design with an explicit `angles` profile
    would silently lose it (an oscillating crank turned fully), so that is refused."""
    if samples is not None and lk.motion.angles is not None:
        raise LinkfabError(
            f"--samples {samples}: {lk.source} has an explicit [motion] angles profile "
            f"({len(lk.motion.angles)} angles); --samples applies to uniform profiles only"
        )


def load_any(path: str | Path, samples: int | None = None) -> tuple[Linkage, Machine | None]:
    """(the linkage, None) of a design file, or (the merged linkage, the Machine) of a
    machine file (`[[modules]]`), with `samples` uniform samples when given.

    Raises:
        DesignError: a malformed file (exit 2), naming it.
        LockupError: a machine's module cannot turn a whole cycle (exit 1).
    """
    if not is_machine(path):
        lk = load(path)
        refuse_samples_on_profile(lk, samples)
        return lk, None
    m = load_machine(path)
    if samples is not None:
        m = m.with_samples(samples)
    return m.linkage, m


def machine_line(m: Machine) -> str:
    """One line of what a machine is, printed before a command's own summary."""
    mods = ", ".join(f"{x.phase:g}°" + (" (pair)" if x.mirror else "") for x in m.modules)
    motor = m.drive.motor or "a motor"
    return (f"machine: {len(m.modules)} module{'s' if len(m.modules) != 1 else ''} on one "
            f"crankshaft at phases {mods}; {sum(x.legs for x in m.modules)} legs, "
            f"{len(m.feet)} feet, 1 motor ({motor}, {m.drive.shaft.text}), shaft axis "
            f"({m.axis[0]:g}, {m.axis[1]:g}) turning {m.direction}")
