"""MuJoCo digital twin of a torso design: MJCF export, statics, modes and servo replay.

The twin is the ``vertebrae`` backbone geometry (rigid disks, spring joints, tendons as chords
between disk holes) built in an independent physics engine, with the servos as force-limited,
pull-only position actuators on the tendon lengths. See :mod:`cauto_opt.twin.mjcf`.
"""

from cauto_opt.twin.error_maps import (
    ErrorMap,
    error_map,
    error_map_columns,
    error_map_figures,
    plot_error_map,
    write_error_map_csv,
)

__all__ = ["ErrorMap", "error_map", "error_map_columns", "error_map_figures", "plot_error_map", "write_error_map_csv"]
