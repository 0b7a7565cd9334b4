"""Synthesis: sweeps over joint coordinates and multi-start synthesis, on one engine.

    spec        the sweep / synthesis file → SweepSpec; `bind` checks it against a design
    screen      variants of a chunk → one batched simulate → feasibility, objectives, score
    objectives  the scores, vectorised over variants (curve, points, gait, area)
    sweep       every chunk on the engine, streamed to disk → table, the best K designs
    evolve      differential evolution of the best screened, a generation per simulate
    minimax     many starts refined at once by their largest target distance
    synthesize  screening, evolution, minimax, then the best few refined by the editor
                → the best design
    engine      the tasks on Dask: an embedded LocalCluster, or --scheduler ADDRESS
    worker      inside an engine worker: signals, and dying with the parent
"""

from linkfab.synthesis.spec import SpecError, SweepSpec, bind, read_sweep, sweep_from_dict

__all__ = ["SpecError", "SweepSpec", "bind", "read_sweep", "sweep_from_dict"]
