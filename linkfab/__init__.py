"""linkfab: planar linkage designs to verified, fabricable parts.

Pipeline: design (load) → plan (rule order) → motion (simulate, derivatives) → checks
(cycle, layers, interference) → parts (CAD) → exports; `build` runs it in order.
Heavy CAD libraries load only when parts, exports or interference are used.
"""

__version__ = "0.1.0"  # first: submodules (report.json) read it while the package loads


from linkfab.checks.interference import (
    Collision,
    InterferenceReport,
    PairResult,
    check_interference,
)
from linkfab.editing.editor import EditProblem, EditResult, edit
from linkfab.editing.spec import EditSpec, read_spec
from linkfab.errors import (
    CheckError,
    DesignError,
    DriveError,
    EditError,
    InterferenceError,
    InternalError,
    LayeringError,
    LinkfabError,
    LockupError,
    MarginError,
    OutputError,
)
from linkfab.kinematics.cycle import check_cycle
from linkfab.kinematics.motion import Motion, simulate
from linkfab.layering.assign import assign_layers
from linkfab.layering.result import Clearance, Conflict, Layering
from linkfab.model.design import Component, Fabrication, Linkage, MotionSettings, Motor, load, loads
from linkfab.model.machine import Machine, Module, load_machine
from linkfab.model.plan import Plan, Step, plan
from linkfab.pipeline.batch import BatchItem, build_many
from linkfab.pipeline.build import BuildResult, build
from linkfab.pipeline.machine import (
    MachineBuildResult,
    VerifiedMachine,
    build_machine,
    verify_machine,
)
from linkfab.pipeline.stages import BuildOptions, Verified, verify

__all__ = [
    "BatchItem",
    "BuildOptions",
    "BuildResult",
    "CheckError",
    "Clearance",
    "Collision",
    "Component",
    "Conflict",
    "DesignError",
    "DriveError",
    "EditError",
    "EditProblem",
    "EditResult",
    "EditSpec",
    "Fabrication",
    "InterferenceError",
    "InterferenceReport",
    "InternalError",
    "Layering",
    "LayeringError",
    "Linkage",
    "Machine",
    "MachineBuildResult",
    "Module",
    "LinkfabError",
    "LockupError",
    "MarginError",
    "Motion",
    "MotionSettings",
    "Motor",
    "OutputError",
    "PairResult",
    "Plan",
    "Step",
    "Verified",
    "VerifiedMachine",
    "assign_layers",
    "build",
    "build_machine",
    "build_many",
    "verify",
    "verify_machine",
    "check_cycle",
    "check_interference",
    "edit",
    "load",
    "load_machine",
    "loads",
    "plan",
    "read_spec",
    "simulate",
]
