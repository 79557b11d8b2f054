"""Typed errors a user can cause. Each carries one clear sentence; the CLI prints it and exits 2.

Raise these (never bare ``ValueError``) for anything caused by input, files, hardware or configuration, so
that ``lgdkit`` never shows a traceback for a user's mistake. Internal bugs stay ordinary exceptions.
"""


class LgdkitError(Exception):
    """Base class: ``str(err)`` is one sentence a user can act on."""

    exit_code = 2


class InputError(LgdkitError):
    """Bad command-line arguments or API inputs (missing file, unreadable image, empty prompt, ...)."""


class DataFormatError(LgdkitError):
    """A dataset file is malformed, of an unknown layout, or unsafe to load (e.g. a pickle that runs code)."""


class ModelFileError(LgdkitError):
    """A checkpoint or exported artifact is missing, corrupted, of another version, or not an lgdkit file."""


class WeightsNotFoundError(LgdkitError):
    """Pretrained encoder weights are not installed and no local directory was given."""


class NotAvailableError(LgdkitError):
    """A feature that is not available here: on this machine (a driver, a device, an optional package) or
    in this context (the oracle detector without the simulator's ground truth); says so plainly."""


class BackendError(LgdkitError):
    """A robot, gripper or camera backend failed (not connected, lost, bad configuration)."""


class SafetyError(BackendError):
    """A request outside the robot profile's limits (workspace, joint, speed, force) was refused."""


class UnreachableError(BackendError):
    """A pose the robot cannot reach (inverse kinematics failed or the pose is outside the workspace)."""


class GripperError(BackendError):
    """The gripper reported a fault, timed out, or stopped sending its heartbeat."""


class GripperTimeoutError(GripperError):
    """No answer from the gripper within the configured timeout."""


class HeartbeatLostError(GripperError):
    """The gripper's heartbeat stopped arriving."""


class GripperFaultError(GripperError):
    """The gripper's status frame carries fault bits."""


class CalibrationError(LgdkitError):
    """Calibration could not be computed or a calibration file is invalid or for another setup."""
