"""Recorded IMU data: read, check, detect the schedule, write.

An engineer with a turntable records the IMU during the alignment and wants the
attitude from that recording, and whether the plan delivered what was predicted. This
subpackage is the data side: it reads recordings made by other tools (PSINS MAT files,
CSV, NPZ, HDF5), converts them at the boundary to schedopt's terms (SI; IMU frame x
right, y forward, z up; increments over each sample interval, time at its end), checks
them, finds the schedule the turntable actually ran, and writes the same formats.

Modules
-------
description
    :class:`Description`, the validated layout of a file, the PSINS preset and
    :func:`description_from_dict` for ``[data]`` tables (keys in its docstring).
recording
    :class:`Recording`, :class:`Chunk`, :class:`RecordingError` and the structural
    checks (finite samples, increasing time, gaps and jumps).
io
    :func:`read`, :func:`iter_chunks` and :func:`write` for all formats, on the format
    modules ``csvio``, ``npzio``, ``hdf5io`` and ``psins`` (MAT files and the PSINS
    conventions).
checks
    Physical checks of the static parts: gravity and Earth-rate magnitudes (wrong
    units, rates given as increments, wrong sample interval), a base that is not
    static, too short a lead-in.
detect
    :func:`detect_schedule`: dwells, turns, turn axes and index angles from the gyros.
"""

from .checks import MIN_LEAD_IN_S, CheckReport, check_recording
from .description import (FORMATS, KEYS, Description, default_description, description_from_dict,
                          psins_preset, schedopt_layout)
from .detect import DetectedSchedule, detect_schedule
from .io import iter_chunks, read, write
from .recording import Chunk, Recording, RecordingError

__all__ = ["FORMATS", "KEYS", "MIN_LEAD_IN_S", "CheckReport", "Chunk", "DetectedSchedule", "Description",
           "Recording", "RecordingError", "check_recording", "default_description", "description_from_dict",
           "detect_schedule", "iter_chunks", "psins_preset", "read", "schedopt_layout", "write"]
