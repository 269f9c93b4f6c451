"""Controllers: sliding surfaces, reaching laws, and their composition; PD+ and PID."""

from .implicit import ConditionedImplicitArmST as ConditionedImplicitArmST
from .implicit import ImplicitSTController as ImplicitSTController
from .implicit import ImplicitSuperTwisting as ImplicitSuperTwisting
from .implicit import arm_conditioned_implicit_st as arm_conditioned_implicit_st
from .implicit import arm_implicit_st as arm_implicit_st
from .implicit import exo_implicit_st as exo_implicit_st
from .implicit import implicit_st_step as implicit_st_step
from .implicit_params import implicit_st_region as implicit_st_region
from .implicit_params import implicit_st_region_inv as implicit_st_region_inv
