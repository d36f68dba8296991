"""The paper's Table 1: the one place its numbers live.

Every default elsewhere (plant parameters, controller gains, scenario set-points, FMU start
values) is read from here, so the model description, the code and the report cannot drift.
Units are SI. Values the paper leaves out are NOT here; they live in
`controllers/chosen_values.py` with their reasons.
"""
from math import pi

# --- space robot (Fig. 3, Table 1) -----------------------------------------------------------
L0 = 1.5                      # m, distance O0-O1 (base centre to joint 1) at chi = 0
LINK_LENGTHS = (1.5, 1.0)     # m, l1, l2
M0 = 40.0                     # kg, base mass
J0 = 34.17                    # kg m^2, base inertia about its centre of mass
RHO = (3.5, 1.1)              # kg/m, linear densities rho1, rho2
EI = (50.0, 50.0)             # N m^2, bending stiffness (EI)1, (EI)2
K_CHI = 500.0                 # N/m, base spring stiffness
MODES = (2, 2)                # kappa1, kappa2: truncated modes per link

# --- controllers -----------------------------------------------------------------------------
N_RULES = 5                   # gamma, number of fuzzy rules
LAMBDA1 = 0.01                # leakage of W_hat (Eq. 35)
LAMBDA2 = 0.01                # leakage of mu_hat (Eq. 36)
BETA1 = 20.0                  # beta1 = diag{20, ..., 20} (Eq. 35)
BETA2 = 0.01                  # beta2 = diag{0.01, 0.01, 0.01} (Eq. 36)
C1 = 10.0                     # first surface gain (Eq. 25)
C2 = 20.0                     # second surface gain (Eq. 34)
LQR_Q = 1.0                   # Q = diag{1, ..., 1} (Eq. 56)
LQR_R = 1.0                   # R = diag{1, 1, 1} (Eq. 56)

# --- scenario --------------------------------------------------------------------------------
Q_DESIRED = (-pi / 4, pi / 2, pi / 3)                     # rad, q_d
Q_INITIAL = (-pi / 4 - 0.1, pi / 2 + 0.2, pi / 3 + 0.3)   # rad, q(0)
CHI_INITIAL = 0.0                                         # m, chi(0)
STOP_TIME = 20.0                                          # s
SCORE_WINDOW = (18.0, 20.0)                               # s, the window of the paper's error bounds (Figs. 7-8)
