"""The reference robot of the errata: the LEGO NXTway-GS, with the values of shared/paper/NOTES.md.

Y. Yamamoto, "NXTway-GS Model-Based Design", 2008.  ``derive/`` keeps its own copy of these numbers
(it reads nothing of the runtime); the runtime's preset of the same name holds
the same values, and a test checks that the two agree.
"""

from __future__ import annotations

__all__ = ["NXTWAY_GS"]

_MP, _L, _D, _DEPTH, _MW, _R = 0.6, 0.072, 0.14, 0.04, 0.03, 0.04

# Robot-file key -> value, SI units.
NXTWAY_GS = {
    "gravity": 9.81,                                   # m/s^2
    "body_mass": _MP,                                  # kg
    "com_distance": _L,                                # m, H/2 with H = 0.144 m
    "body_pitch_inertia": 0.0010368,                   # kg m^2, Mp l^2 / 3
    "body_yaw_inertia": 0.00106,                       # kg m^2, Mp (D^2 + depth^2) / 12
    "wheel_mass": _MW,                                 # kg
    "wheel_radius": _R,                                # m
    "wheel_inertia": 0.000024,                         # kg m^2, Mw r^2 / 2
    "track_width": _D,                                 # m
    "torque_constant": 0.317,                          # N m/A
    "back_emf_constant": 0.468,                        # V s/rad
    "armature_resistance": 6.69,                       # Ohm
    "gear_ratio": 1.0,                                 # -
    "rotor_inertia": 1e-5,                             # kg m^2
    "motor_friction": 0.0022,                          # N m s/rad
    "floor_friction": 0.0,                             # N m s/rad
    # The 3-D model's inertias (derive/parameters3d.py): a box of height H = 0.144 m and width D,
    # Mp (H^2 + D^2) / 12, and a thin disc, Jw / 2.
    "body_roll_inertia": 0.0020168,                    # kg m^2
    "wheel_diametral_inertia": 0.000012,               # kg m^2
}
