"""The source papers' settings, defined once: the controllers' defaults, the reproductions (``stjax reproduce``),
the tuning presets (``stjax tune``) and the command line all import them from here.

* The arm paper: Ibarra et al. 2022 (super-twisting and PD+ on a 4-DOF anthropomorphic arm, Table 1 and its
  simulations): the ST gains (k1 = 1.5 sqrt(L), k2 = 1.1 L for L = 1800, rounded), the surface slope, the PD+ design
  (kp = wn^2, kv = 2 zeta wn), the disturbance F = -0.8 cos(2t + 0.5 q + 0.2 qd), the 2.5 N m actuator limit, the
  19 s horizon and the 1 ms sample period.
* The exoskeleton paper: Zhang, Zhang & Sun, Actuators 12(1):32, 2023 (Tables 1 and 2, cases 1-4): the STSMC /
  ISTSMC gains and exponents, the surface it prints (not Hurwitz: refused, docs/exoskeleton.md), the controller
  period, the case-2 fault and the case-4 task. ``stjax.reproduce.exo_setting`` adds our choices beside them.
"""

# -- the arm paper ---------------------------------------------------------------------------------------------------
ARM_ST_K1 = 63.0  # [-] 1.5 sqrt(1800) = 63.6, the paper's 63
ARM_ST_K2 = 1980.0  # 1.1 x 1800
ARM_ST_SLOPE = 2.9  # [1/s] the surface slope
ARM_ST_L = 1800.0  # the perturbation-rate bound the paper designs for
ARM_PD_WN = (5.2, 4.8, 4.0, 3.5)  # [rad/s] per joint
ARM_PD_ZETA = 0.7
ARM_PD_KP = tuple(round(w * w, 4) for w in ARM_PD_WN)  # kp = wn^2: (27.04, 23.04, 16.0, 12.25)
ARM_PD_KV = tuple(round(2 * ARM_PD_ZETA * w, 4) for w in ARM_PD_WN)  # kv = 2 zeta wn: (7.28, 6.72, 5.6, 4.9)
ARM_TORQUE_LIMIT = 2.5  # [N m] every joint
ARM_F_AMPLITUDE, ARM_F_OMEGA, ARM_F_Q_GAIN, ARM_F_QD_GAIN = 0.8, 2.0, 0.5, 0.2  # F = -A cos(w t + a q + b qd)
ARM_HORIZON = 19.0  # [s]
ARM_DT = 1e-3  # [s] sample period (and RK4 step)

# -- the exoskeleton paper -------------------------------------------------------------------------------------------
EXO_K1, EXO_K2 = 40.0, 200.0  # Table 2
EXO_LAM_STSMC, EXO_LAM_ISTSMC = -0.5, -0.3  # the reaching-law exponent: classic STSMC, the paper's ISTSMC
EXO_LAMS_CASE3 = (-0.45, -0.3, -0.1)
EXO_C_PAPER = (50.0, 1.0, 1.0)  # Table 2's surface (not Hurwitz: refused)
EXO_C_USED = (125.0, 75.0, 15.0)  # ours: a triple pole at -5
EXO_PID_GAINS = dict(kp=(0.15, 2.0), ki=(1.0, 13.0), kd=(0.001, 0.005))  # Table 2, per joint
EXO_TS = 0.01  # [s] controller period (Table 1)
EXO_T_FAULT, EXO_FAULT_GAIN = 5.9, 1.5  # case 2: +50 % torque output on joint 2 from 5.9 s
EXO_SINE_AMP_DEG, EXO_SINE_OMEGA = (-15.0, 20.0), 0.5  # case 4: qr1 = -15 sin(0.5 t) deg, qr2 = 20 sin(0.5 t) deg
