"""Sensorless force estimation for robot arms: URDF dynamics, the online estimator and
identification of the Rust crate `sensorless`. Arrays are float64 numpy arrays; every vector
follows `Model.joint_names`; errors raise ValueError with the CLI's message."""

from typing import Any, Mapping, Optional, Sequence, Union

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Array = npt.NDArray[np.float64]

__version__: str

class Model:
    """A robot model built from a URDF (coordinates: the independent moving joints, depth-first
    from the root; parameters: 10 inertial per moving body, Pinocchio's order, then friction
    `fv`, `fc` per joint, then armature)."""

    @staticmethod
    def from_urdf(
        path: str,
        lock: Optional[Mapping[str, float]] = None,
        gravity: Optional[ArrayLike] = None,
        strict: bool = False,
        friction: bool = True,
    ) -> "Model":
        """Reads a URDF. `lock`: joints fixed at a value; `gravity`: root-frame vector (default
        [0, 0, -9.81]); `strict`: non-physical inertias are errors; `friction=False`: no joint
        friction (the rigid-body terms alone, as Pinocchio)."""
    @property
    def name(self) -> str: ...
    @property
    def nq(self) -> int:
        """Number of coordinates."""
    @property
    def nv(self) -> int: ...
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def frame_names(self) -> list[str]: ...
    @property
    def default_frame(self) -> str:
        """The frame used when none is named (the deepest link)."""
    @property
    def param_names(self) -> list[str]: ...
    @property
    def gravity_vector(self) -> Array: ...
    @property
    def warnings(self) -> list[str]: ...
    def params(self) -> Array:
        """The parameter vector π: `regressor(q, dq, ddq) @ params() == rnea(q, dq, ddq)`."""
    def with_params(self, p: ArrayLike) -> "Model":
        """A copy with the parameter vector `p`."""
    def rnea(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> Array:
        """Inverse dynamics τ = M(q)q̈ + c(q,q̇) + g(q) + τ_f(q̇)."""
    def crba(self, q: ArrayLike) -> Array:
        """Mass matrix M(q), n × n (both triangles)."""
    def aba(self, q: ArrayLike, dq: ArrayLike, tau: ArrayLike) -> Array:
        """Forward dynamics q̈."""
    def gravity(self, q: ArrayLike) -> Array:
        """Gravity torques g(q)."""
    def coriolis(self, q: ArrayLike, dq: ArrayLike) -> Array:
        """Coriolis and centrifugal torques c(q, q̇)."""
    def friction(self, dq: ArrayLike) -> Array:
        """Joint friction τ_f(q̇)."""
    def regressor(self, q: ArrayLike, dq: ArrayLike, ddq: ArrayLike) -> Array:
        """Joint-torque regressor Y, n × len(param_names)."""
    def frame_jacobian(self, frame: str, q: ArrayLike) -> Array:
        """6 × n Jacobian of the frame origin, rows vx vy vz wx wy wz, world axes
        (Pinocchio's LOCAL_WORLD_ALIGNED)."""
    def frame_pose(self, frame: str, q: ArrayLike) -> Array:
        """4 × 4 homogeneous pose of the frame in the world frame."""

class Estimator:
    """The sensorless force estimator (what `sensorless estimate` runs), causal."""

    def __init__(
        self,
        model: Model,
        *,
        frame: Optional[str] = None,
        observer: Optional[str] = None,
        adapt: Union[str, Sequence[str], None] = None,
        method: Optional[str] = None,
        learn_until: Union[float, str, None] = None,
        cutoff_hz: Optional[float] = None,
        filter_order: Optional[int] = None,
        wrench: bool = False,
        payload: Union[float, Sequence[float], None] = None,
        initial: Optional[Mapping[str, float]] = None,
        **settings: Any,
    ) -> None:
        """Keywords as `estimate`'s flags; any other field of estimator.toml's `[estimator]`
        table (`gamma`, `forgetting`, `contact_ratio`, ...) as a keyword."""
    @property
    def columns(self) -> list[str]:
        """The output columns, as `estimate` writes them."""
    @property
    def param_names(self) -> list[str]: ...
    @property
    def frame(self) -> str: ...
    def bandwidth(self) -> tuple[float, int, float]:
        """(cutoff_hz, filter_order, velocity_noise)."""
    def step(
        self, t: float, q: ArrayLike, dq: Optional[ArrayLike], tau: ArrayLike
    ) -> dict[str, float]:
        """One tick; returns the output row {column: value}. `dq=None` differentiates q."""
    def run(
        self, t: ArrayLike, q: ArrayLike, dq: Optional[ArrayLike], tau: ArrayLike
    ) -> dict[str, Array]:
        """The whole log (t: N, q/dq/tau: N × n) in Rust; {column: array of N}."""

def identify(
    model: Model,
    t: ArrayLike,
    q: ArrayLike,
    dq: Optional[ArrayLike],
    tau: ArrayLike,
    params: Union[str, Sequence[str]],
    start: Optional[float] = None,
    until: Optional[float] = None,
    filter_hz: float = 5.0,
    regularization: float = 1e-6,
) -> dict[str, Any]:
    """Fits `params` (masses, friction, base, inertial or names) over [start, until] of a
    contact-free log. Returns what `identify --json` prints, plus `values`, `names` and
    `params_full` (for `Model.with_params`)."""
