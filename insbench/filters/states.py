"""The error state of ekf, ekf-sf and ekf-nhc: its layout (slices of each block) and sizes.

Plain constants, shared by the filter (insbench.filters.ekf) and its numba kernels
(insbench.filters.dynamics).
"""

# Error-state layout: ekf uses the first 15; ekf-sf 21, or all 33 where the grade's
# datasheet defines a misalignment.
POS, VEL, ATT = slice(0, 3), slice(3, 6), slice(6, 9)
ACC_BIAS, GYRO_BIAS = slice(9, 12), slice(12, 15)
ACC_SF, GYRO_SF = slice(15, 18), slice(18, 21)
ACC_MIS, GYRO_MIS = slice(21, 27), slice(27, 33)
N_STATES, N_STATES_SF, N_STATES_MIS = 15, 21, 33
E, N, U = 0, 1, 2  # axes inside a block
# The misalignment states: element (i, j) of the off-diagonal of M, in this order.
OFF_DIAGONAL = ((0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1))
