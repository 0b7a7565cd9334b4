"""Helpers shared by the command modules."""

from __future__ import annotations

from linkfab.errors import LinkfabError
from linkfab.model.design import Linkage


def refuse_samples_on_profile(lk: Linkage, samples: int | None) -> None:
    """`--samples` makes a uniform profile; a design with an explicit `angles` profile
    would silently lose it (an oscillating crank turned fully), so that is refused."""
    if samples is not None and lk.motion.angles is not None:
        raise LinkfabError(
            f"--samples {samples}: {lk.source} has an explicit [motion] angles profile "
            f"({len(lk.motion.angles)} angles); --samples applies to uniform profiles only"
        )
