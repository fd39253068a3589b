"""The imitation policy's inputs and outputs, defined once: the data export and the node both
build the feature vector through `features`.

Command k+1 answers measurement k and reference k+1 (the graph's cycle convention):
x(k) = [T_out(k), e_Tout = T_ref(k+1) - T_out(k), NOx(k), P_man(k), n(k+1)] and the target is
the NMPC's command k+1 = [FQ, SOI, VGT]. The speed is reference k+1's: the speed command k+1
will run at, which is also the speed the NMPC plans with.
"""
from __future__ import annotations

FEATURE_NAMES = ("torque_nm", "torque_error_nm", "nox_ppm", "p_man_pa", "speed_rpm")
OUTPUT_NAMES = ("fq_mg", "soi_cad_atdc", "vgt_pct")
OUTPUT_KEYS = ("fq", "soi", "vgt")          # short names in results (eval-imitation --json)


def features(torque_nm, nox_ppm, p_man_pa, torque_ref_next_nm, speed_next_rpm):
    """Feature tuple from measurement k and reference k+1; scalars or equal-length arrays
    (np.column_stack(features(...)) gives the table)."""
    return (torque_nm, torque_ref_next_nm - torque_nm, nox_ppm, p_man_pa, speed_next_rpm)
