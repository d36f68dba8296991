"""Every value the paper leaves out, in one place, each with its reason and evidence.

Table 1 values live in plant/table1.py; this module holds only what the paper does not state.
Evidence: orchestrator/monolithic.py (continuous-time closed loop: flexible plant + DSC + LQR +
dead zone, BDF, 20 s, 2-25 s wall per run); the metric is the paper's, max |e| over
[18, 20] s for (base, joint 1, joint 2), rad. Full table and discussion: docs/chosen_values.md.
Paper targets: DSC-wAFA 1.1e-3, 5e-4, 1.1e-4; DSC-woAFA 1.4e-3, 0.03, 0.1 (joints not converging).
"""

# --- dead zone (Eq. 21) ------------------------------------------------------------------------
# Arrangement: "joint_command" (the dead zone acts on tau_c + tau_f of each joint, as a physical
# actuator does). Reason: with "slow_command" (Eqs. 13, 19 literally) the fast controller's
# z_bar(tau_c) term re-injects the part of tau_c the dead zone removed, and the dead zone has no
# effect at all: +-6/+-20 N m gives woAFA 1.0e-4, 1.0e-5, 3.0e-7 rad, the same as no dead zone
# (1.1e-4, 1.2e-5, 3.6e-7), contradicting the paper's premise (Fig. 8). With "joint_command"
# the dead zone bites: woAFA joints stop at 2.6e-2, 1.3e-2 rad (paper 0.03, 0.1).
DEAD_ZONE_ARRANGEMENT = "joint_command"
# Widths +-5 N m, symmetric, on both joints: ~8 % of the peak initial command (60 N m on joint 2),
# a plausible motor/gear dead band; woAFA's stuck joint error is of the paper's order (2.6e-2 vs
# 0.03 on joint 1). +-6 N m gives 3.2e-2, 1.5e-2; +-6/+-20 gives 2.8e-2, 2.7e-2: the paper's 0.1
# on joint 2 would need an implausibly wide dead zone, so no per-joint calibration is attempted.
DEAD_ZONE_B_L = (-5.0, -5.0)      # N m, left widths b_l1, b_l2
DEAD_ZONE_B_R = (5.0, 5.0)        # N m, right widths b_r1, b_r2
# Unit slopes: the dead zone only removes torque, no gain error (slopes 0.5 and 3 on the rigid
# slow loop change nothing qualitatively: hunting of the same amplitude with the approximator).
DEAD_ZONE_M_L = (1.0, 1.0)        # left slopes m_l1, m_l2
DEAD_ZONE_M_R = (1.0, 1.0)        # right slopes m_r1, m_r2

# --- DSC filter (Eq. 26) -----------------------------------------------------------------------
# eta2 = 0.01 s: ten times faster than the first surface (1/c1 = 0.1 s), the usual DSC choice.
# joint_command wAFA: 0.001 s -> 4.5e-3, 2.0e-2, 9.2e-3; 0.01 s -> 3.6e-3, 9.9e-3, 9.3e-3;
# 0.1 s -> 3.2e-3, 3.0e-2, 1.6e-2 with 1.9e-3 m residual vibration. 0.01 s is no worse than a
# smaller value and keeps the closed loop less stiff.
ETA2 = 0.01                       # s, filter time constant eta2

# --- fuzzy approximator (Eqs. 30-31) ----------------------------------------------------------
# gamma = 5 rules (Table 1); each rule's centre is one scalar broadcast over all 4(n+1) inputs,
# spread evenly over [-2, 2] (the range of the angles, rad, and rates, rad/s, of the task), unit
# widths (their natural scale). At the target A = [q_d, 0, q_d, 0] the rule centred at 0 carries
# 91 % of the weight (|O|^2 = 0.84). Widths 0.3, 3, 10 give wAFA joint errors 1.5e-2/1.1e-2,
# 7.7e-3/3.1e-3, 1.6e-2/3.1e-3 (unit: 9.9e-3/9.3e-3), all a hunting limit cycle; none converges.
FUZZY_CENTRE_RANGE = (-2.0, 2.0)
FUZZY_WIDTH = 1.0

# --- nominal model of the slow controller (Eq. 20) ---------------------------------------------
# The controller's M_ss_hat, h_ss_hat come from a plant with 10 % inertia errors (m0, rho low,
# J0 high), so that T_Delta != 0 as the paper assumes. Effect small next to the dead zone:
# nominal = true gives woAFA 2.7e-4, 2.6e-2, 1.3e-2 and wAFA 4.5e-3, 2.0e-2, 7.7e-3; 30 % errors
# (0.7/1.3) give 2.2e-4, 1.8e-3, 1.3e-2 and 4.0e-3, 2.8e-2, 1.4e-2 (where the joints stop in
# the dead zone depends on the transient).
NOMINAL_MASS_FACTOR = 0.9         # m0_hat = 0.9 m0, rho_hat = 0.9 rho
NOMINAL_INERTIA_FACTOR = 1.1      # J0_hat = 1.1 J0

# --- reference (Table 1: q_d is the terminal configuration) --------------------------------------
# "constant": the set-point q_d from t = 0, so the initial error is the paper's q(0) - q_d =
# (-0.1, 0.2, 0.3) rad. "quintic" (duration below) is available; on the rigid slow loop it
# changes the wAFA joint errors at 18-20 s (5 s: 2.4e-2/2.5e-2, 10 s: 1.4e-2/1.1e-2) but not
# the hunting.
REFERENCE_PROFILE = "constant"
REFERENCE_DURATION = 5.0          # s, duration of the quintic profile when that one is chosen

# --- fast controller sampling (discrete design only) ----------------------------------------
# 1 ms: the discrete LQR designed at 1 ms is stable on the fast subsystem (tested); the paper's
# continuous gain, with its -7,900 rad/s pole, is not when applied through a 1 ms hold.
FAST_SAMPLE_PERIOD = 1e-3         # s, sample period of the discrete LQR design

# --- robust anti-dead-zone term (NOT IN THE PAPER; controllers/dsc.py, off by default) ---------
# tau_c,j -= k_r tanh(sigma_j / eps), sigma = c1 s1 - lambda_r v2d' / c1, on the joints. The dead zone is m v + d(v) with
# |d(v)| <= m max(b_r, -b_l) (Wang et al. 2004); the term acts on the command, before the slope m, so
# it must exceed |d| / m = max(b_r, -b_l), the widest dead band in command units, to push a joint
# through the band (at rest a joint stops once |201 s1 + k_r tanh(c1 s1 / eps)| < b:
# docs/chosen_values.md). A bound set from m b instead falls short where m < 1 (the fidelity
# study's sample 99: b_r1 = 12.4, m_r1 = 0.81). Default: 10 % above the bound of the widths above,
# so the default follows the dead zone chosen here.
ROBUST_MARGIN = 1.1


def robust_bound(b_r, b_l) -> float:
    """The widest dead band of the joints in command units, max_j max(b_r,j, -b_l,j) (N m): what
    the robust term's k_r must exceed (docs/chosen_values.md)."""
    return max(max(b_r), max(-b for b in b_l))


ROBUST_BOUND = robust_bound(DEAD_ZONE_B_R, DEAD_ZONE_B_L)                         # N m
ROBUST_GAIN = ROBUST_MARGIN * ROBUST_BOUND                                        # N m
ROBUST_WIDTH = 2e-3               # rad/s, boundary layer eps of the tanh
ROBUST_RATE_WEIGHT = 1.0          # weight of the filtered rate in the surface c1 s1 - lambda_r v2d' / c1
# The term's slope at sigma = 0 is, above 1/eta2, a stiffness K = (k_r / eps) (c1 + lambda_r / eta2) on
# each joint, which a torque held over the step h integrates stably while K h^2 / J_eff stays near or
# below 1 (J_eff: the joint's inertia at high frequency). The defaults give 1.2 on the paper plant
# at 50 us (J_eff ~ 6e-4 kg m^2). The practical plant at 1 ms (J_eff ~ 0.044 kg m^2) needs a
# softer K (0.76 with these) and a higher bound (2 x the remainder bound) to stay as accurate:
# docs/chosen_values.md.
ROBUST_PRACTICAL = {"robust_gain": 2 * ROBUST_BOUND, "robust_width": 6e-3, "robust_rate_weight": 0.1}
