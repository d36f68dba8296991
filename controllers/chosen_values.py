"""Every value the paper leaves out, in one place, each with its reason and evidence.

Table 1 values live in plant/table1.py; this module holds only what the paper does not state.
Evidence figures come from orchestrator/monolithic.py (continuous-time closed loop, stiff
solver, 20 s); see docs/chosen_values.md for the study.
"""
from math import pi

# --- dead zone (Eq. 21) ------------------------------------------------------------------------
# Provisional (updated by the study): +-5 N m, unit slopes, on the whole joint command.
DEAD_ZONE_B_L = (-5.0, -5.0)      # N m, left widths b_l1, b_l2
DEAD_ZONE_B_R = (5.0, 5.0)        # N m, right widths b_r1, b_r2
DEAD_ZONE_M_L = (1.0, 1.0)        # left slopes m_l1, m_l2
DEAD_ZONE_M_R = (1.0, 1.0)        # right slopes m_r1, m_r2
DEAD_ZONE_ARRANGEMENT = "joint_command"

# --- DSC filter (Eq. 26) -----------------------------------------------------------------------
ETA2 = 0.01                       # s, filter time constant eta2

# --- fuzzy approximator (Eqs. 30-31) ----------------------------------------------------------
# gamma = Table 1's N_RULES rules; each rule's centre is one scalar broadcast over all 4(n+1)
# inputs, spread evenly over [-2, 2] rad (rad/s), unit widths.
FUZZY_CENTRE_RANGE = (-2.0, 2.0)
FUZZY_WIDTH = 1.0

# --- nominal model of the slow controller (Eq. 20) ---------------------------------------------
# The controller's M_ss_hat, h_ss_hat come from a plant with these relative errors on the
# inertia parameters (the paper claims robustness to unknown inertia parameters).
NOMINAL_MASS_FACTOR = 0.9         # m0_hat = 0.9 m0, rho_hat = 0.9 rho
NOMINAL_INERTIA_FACTOR = 1.1      # J0_hat = 1.1 J0

# --- reference (Table 1: q_d is the terminal configuration) --------------------------------------
REFERENCE_PROFILE = "constant"    # set-point q_d from t = 0: the paper's initial error q(0) - q_d
REFERENCE_DURATION = 5.0          # s, duration of the quintic profile when that one is chosen

# --- fast controller sampling (discrete design only) ----------------------------------------
FAST_SAMPLE_PERIOD = 1e-3         # s, sample period of the discrete LQR design
