"""stjax: differentiable simulation of robot manipulators under super-twisting sliding-mode control.

The public API is re-exported here; everything else is private. x64 is never switched on at import: call
``jax.config.update("jax_enable_x64", True)`` yourself for float64 (the CLI and the tests do).
"""

__version__ = "0.1.0"

# Nonsmooth primitives (gradient-safe sign and signed powers)
from ._math import safe_norm as safe_norm
from ._math import sig as sig
from ._math import sign as sign
from ._math import smooth_sig as smooth_sig
from ._math import smooth_sign as smooth_sign

# Plants: the rigid manipulator (DH -> M, C, G, FK, IK), the arm paper's arm, the exoskeleton
from .plants.manipulator import bias_torque as bias_torque
from .plants.manipulator import com_positions as com_positions
from .plants.manipulator import coriolis_matrix as coriolis_matrix
from .plants.manipulator import coriolis_product as coriolis_product
from .plants.manipulator import forward_dynamics as forward_dynamics
from .plants.manipulator import forward_kinematics as forward_kinematics
from .plants.manipulator import friction_torque as friction_torque
from .plants.manipulator import geometric_jacobian as geometric_jacobian
from .plants.manipulator import gravity_torque as gravity_torque
from .plants.manipulator import inverse_dynamics as inverse_dynamics
from .plants.manipulator import kinetic_energy as kinetic_energy
from .plants.manipulator import link_jacobians as link_jacobians
from .plants.manipulator import link_transforms as link_transforms
from .plants.manipulator import mass_matrix as mass_matrix
from .plants.manipulator import potential_energy as potential_energy
from .plants.manipulator import SerialManipulator as SerialManipulator
from .plants.arm import anthropomorphic_arm as anthropomorphic_arm
from .plants.arm import ARM_PAPER_ROTATION as ARM_PAPER_ROTATION
from .plants.arm import inverse_kinematics as inverse_kinematics
from .plants.arm import inverse_kinematics_seed as inverse_kinematics_seed
from .plants.arm import UnreachableTargetError as UnreachableTargetError
from .plants.base import ManipulatorPlant as ManipulatorPlant
from .plants.base import RigidArm as RigidArm
from .plants.base import Plant as Plant
from .plants.exoskeleton import exo_a_b as exo_a_b
from .plants.exoskeleton import exo_coriolis as exo_coriolis
from .plants.exoskeleton import exo_dynamics as exo_dynamics
from .plants.exoskeleton import exo_flat_derivatives as exo_flat_derivatives
from .plants.exoskeleton import exo_gravity as exo_gravity
from .plants.exoskeleton import exo_kinetic_energy as exo_kinetic_energy
from .plants.exoskeleton import exo_mass_matrix as exo_mass_matrix
from .plants.exoskeleton import exo_point_mass_positions as exo_point_mass_positions
from .plants.exoskeleton import exo_potential_energy as exo_potential_energy
from .plants.exoskeleton import ExoskeletonParams as ExoskeletonParams
from .plants.exoskeleton import ExoskeletonPlant as ExoskeletonPlant

# MuJoCo twins and the MJX backend
from .plants.mjcf import arm_mujoco_model as arm_mujoco_model
from .plants.mjcf import arm_to_mjcf as arm_to_mjcf
from .plants.mjcf_exo import exo_mjcf as exo_mjcf
from .plants.mjcf_exo import exo_mujoco_dynamics as exo_mujoco_dynamics
from .plants.mjcf_exo import exo_mujoco_model as exo_mujoco_model
from .plants.mjcf_exo import exo_state_to_mujoco as exo_state_to_mujoco
from .plants.mjcf_files import arm_inertia_notes as arm_inertia_notes
from .plants.mjcf_files import export_mjcf as export_mjcf
from .plants.mjx_backend import MJXManipulatorPlant as MJXManipulatorPlant
from .plants.mjx_exo import MJXExoskeletonPlant as MJXExoskeletonPlant

# Tasks (references with exact derivatives)
from .tasks import arm_paper_task as arm_paper_task
from .tasks import ArmPaperPath as ArmPaperPath
from .tasks import IKJointTask as IKJointTask
from .tasks import SineJointTask as SineJointTask
from .tasks import StepJointTask as StepJointTask
from .tasks import time_derivatives as time_derivatives

# Disturbances (one protocol for both plants) and uncertainty
from .disturbances import ActuatorGainFault as ActuatorGainFault
from .disturbances.base import CosineForm as CosineForm
from .disturbances.base import ZeroForm as ZeroForm
from .disturbances import arm_paper_disturbance as arm_paper_disturbance
from .disturbances import CombinedExoDisturbance as CombinedExoDisturbance
from .disturbances import CosineStateDisturbance as CosineStateDisturbance
from .disturbances import Disturbance as Disturbance
from .disturbances import ExoDisturbance as ExoDisturbance
from .disturbances import ExoDisturbanceTerms as ExoDisturbanceTerms
from .disturbances import LoadPulse as LoadPulse
from .disturbances import NoDisturbance as NoDisturbance
from .disturbances import NoExoDisturbance as NoExoDisturbance
from .disturbances import OVERLOAD_FAMILY as OVERLOAD_FAMILY
from .disturbances import perturb_arm as perturb_arm
from .disturbances import random_cosine_disturbance as random_cosine_disturbance
from .disturbances import random_overload_disturbance as random_overload_disturbance
from .disturbances import random_sum_of_sines as random_sum_of_sines
from .disturbances import sample_initial_state as sample_initial_state
from .disturbances import SumDisturbance as SumDisturbance
from .disturbances import SumOfSines as SumOfSines
from .disturbances import SumOfSinesExoDisturbance as SumOfSinesExoDisturbance

# Control: surfaces, reaching laws, controllers
from .control.base import Controller as Controller
from .control.base import ControlOutput as ControlOutput
from .control.base import ReachingLaw as ReachingLaw
from .control.base import SlidingModeController as SlidingModeController
from .control.base import SlidingSurface as SlidingSurface
from .control.reaching import FirstOrderSMC as FirstOrderSMC
from .control.reaching import SuperTwisting as SuperTwisting
from .control.arm import arm_pd_plus as arm_pd_plus
from .control.arm import arm_super_twisting as arm_super_twisting
from .control.arm import ArmSlidingSurface as ArmSlidingSurface
from .control.arm import PDPlus as PDPlus
from .control.exo_surface import exo_super_twisting as exo_super_twisting
from .control.exo_surface import FourthOrderSurface as FourthOrderSurface
from .control.exo_surface import hurwitz_coefficients_from_raw as hurwitz_coefficients_from_raw
from .control.exo_surface import hurwitz_raw_from_poles as hurwitz_raw_from_poles
from .control.pid import PID as PID
from .control.conditioned import admissible_u_range as admissible_u_range
from .control.conditioned import arm_conditioned_st as arm_conditioned_st
from .control.conditioned import ConditionedArmST as ConditionedArmST
from .control.implicit import arm_conditioned_implicit_st as arm_conditioned_implicit_st
from .control.implicit import arm_implicit_st as arm_implicit_st
from .control.implicit import ConditionedImplicitArmST as ConditionedImplicitArmST
from .control.implicit import exo_implicit_st as exo_implicit_st
from .control.implicit import implicit_st_step as implicit_st_step
from .control.implicit import ImplicitSTController as ImplicitSTController
from .control.implicit import ImplicitSuperTwisting as ImplicitSuperTwisting
from .control.implicit_params import implicit_st_region as implicit_st_region
from .control.implicit_params import implicit_st_region_inv as implicit_st_region_inv

# Integrators, metrics, one closed loop
from .integrators import integrator_step as integrator_step
from .integrators import INTEGRATORS as INTEGRATORS
from .metrics import MetricsState as MetricsState
from .metrics import frozen_time as frozen_time
from .metrics import Status as Status
from .metrics import STATUS_NAMES as STATUS_NAMES
from .metrics import summarize as summarize
from .simulate import simulate as simulate
from .simulate import SimulationError as SimulationError
from .simulate import Solution as Solution
from ._precision import PrecisionWarning as PrecisionWarning

# Engines and Monte Carlo
from .engines import Exponent as Exponent
from .engines import FastOptions as FastOptions
from .engines import GenericOptions as GenericOptions
from .engines import KernelOptions as KernelOptions
from .engines import make_problem as make_problem
from .engines import Problem as Problem
from .montecarlo import batch_mesh as batch_mesh
from .montecarlo import initialize_distributed as initialize_distributed
from .montecarlo import monte_carlo as monte_carlo
from .montecarlo import MonteCarloResult as MonteCarloResult
from .montecarlo import RunRecord as RunRecord
from .montecarlo import simulate_batch as simulate_batch
from .montecarlo import sweep as sweep
from .montecarlo import SweepResult as SweepResult

# Stability: certificates, L, the canonical super-twisting, linear checks
from .stability import arm_perturbation_derivative as arm_perturbation_derivative
from .stability import boundary_comparison as boundary_comparison
from .stability import canonical_st_euler_step as canonical_st_euler_step
from .stability import canonical_st_tail_norm as canonical_st_tail_norm
from .stability import CanonicalSTTrajectory as CanonicalSTTrajectory
from .stability import conditioned_st_condition as conditioned_st_condition
from .stability import discrete_loop_spectral_radius as discrete_loop_spectral_radius
from .stability import estimate_L as estimate_L
from .stability import hurwitz_check as hurwitz_check
from .stability import hurwitz_poles_to_coefficients as hurwitz_poles_to_coefficients
from .stability import levant_1998_condition as levant_1998_condition
from .stability import levant_1998_gains as levant_1998_gains
from .stability import levant_1998_setting as levant_1998_setting
from .stability import perturbation_rate as perturbation_rate
from .stability import perturbation_rate_bound as perturbation_rate_bound
from .stability import PerturbationRateBound as PerturbationRateBound
from .stability import rk4_stability_check as rk4_stability_check
from .stability import sampled_pd_check as sampled_pd_check
from .stability import SampledLoopReport as SampledLoopReport
from .stability import seeber_horn_2017 as seeber_horn_2017
from .stability.implicit import implicit_st_accuracy as implicit_st_accuracy
from .stability.implicit import implicit_st_perturbation as implicit_st_perturbation
from .stability.implicit import SEEBER_ANDRITSCH_2025 as SEEBER_ANDRITSCH_2025
from .stability.implicit import seeber_andritsch_2025_implicit as seeber_andritsch_2025_implicit
from .stability import simulate_canonical_st as simulate_canonical_st
from .stability import st_necessary_condition as st_necessary_condition
from .stability import st_stability_report as st_stability_report
from .stability import stability_map as stability_map
from .stability import StabilityMap as StabilityMap
from .stability import STCondition as STCondition
from .stability import STStabilityReport as STStabilityReport
from .stability import worst_case_contraction as worst_case_contraction
from .stability import worst_case_critical_k1 as worst_case_critical_k1
from .stability import WORST_CASE_PERTURBATION as WORST_CASE_PERTURBATION
from .stability import worst_case_perturbation as worst_case_perturbation
from .stability import worst_case_st_advance as worst_case_st_advance
from .stability import worst_case_st_init as worst_case_st_init
from .stability import WorstCaseSTState as WorstCaseSTState

# Tuning
from .tune.diagnostics import arm_gradient_diagnostics as arm_gradient_diagnostics
from .tune.family import family_rate_bound as family_rate_bound
from .tune.family import random_phase_disturbance as random_phase_disturbance
from .tune.family import RANDOM_PHASE_FAMILY as RANDOM_PHASE_FAMILY
from .tune.report import check_tuned_json as check_tuned_json
from .tune.report import design_metrics as design_metrics
from .tune.report import lost_tracking as lost_tracking

# Plots, pictures and the papers' reproductions (last: they build on everything above)
from .plotting_stability import plot_stability_map as plot_stability_map
from .plotting import plot_distributions as plot_distributions
from .plotting import plot_envelope as plot_envelope
from .plotting import plot_joint_series as plot_joint_series
from .plotting import plot_series as plot_series
from .render import render_arm_gif as render_arm_gif
from .render import render_exo_gif as render_exo_gif
from .reproduce import reproduce_arm as reproduce_arm
from .reproduce import reproduce_exo as reproduce_exo
