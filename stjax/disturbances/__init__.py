"""Disturbances and uncertainty: one protocol (:mod:`.base`), the manipulator families (:mod:`.arm`), temporary
overloads (:mod:`.pulse`) and the exoskeleton's (:mod:`.exo`)."""

from .arm import CosineStateDisturbance as CosineStateDisturbance
from .arm import SumDisturbance as SumDisturbance
from .arm import SumOfSines as SumOfSines
from .arm import arm_paper_disturbance as arm_paper_disturbance
from .arm import perturb_arm as perturb_arm
from .arm import random_cosine_disturbance as random_cosine_disturbance
from .arm import random_sum_of_sines as random_sum_of_sines
from .arm import sample_initial_state as sample_initial_state
from .base import Disturbance as Disturbance
from .base import ExoDisturbanceTerms as ExoDisturbanceTerms
from .base import NoDisturbance as NoDisturbance
from .exo import ActuatorGainFault as ActuatorGainFault
from .exo import CombinedExoDisturbance as CombinedExoDisturbance
from .exo import ExoDisturbance as ExoDisturbance
from .exo import NoExoDisturbance as NoExoDisturbance
from .exo import SumOfSinesExoDisturbance as SumOfSinesExoDisturbance
from .pulse import LoadPulse as LoadPulse
from .pulse import OVERLOAD_FAMILY as OVERLOAD_FAMILY
from .pulse import random_overload_disturbance as random_overload_disturbance
