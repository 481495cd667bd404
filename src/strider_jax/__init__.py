"""strider_jax: a GPU-vectorised design-space explorer for the STriDER single step."""

from strider_jax.config import Config as Config
from strider_jax.config import Contact as Contact
from strider_jax.config import ControlHold as ControlHold
from strider_jax.config import Precision as Precision
from strider_jax.design import PARAM_NAMES as PARAM_NAMES
from strider_jax.design import PARAMS as PARAMS
from strider_jax.design import Design as Design
from strider_jax.design import default_design as default_design
from strider_jax.design import design_from_columns as design_from_columns
from strider_jax.design import make_design as make_design
from strider_jax.design import stack_designs as stack_designs
from strider_jax.design import validate_design as validate_design
from strider_jax.failure import Failure as Failure
from strider_jax.integrate import Trajectory as Trajectory
from strider_jax.metrics import METRIC_NAMES as METRIC_NAMES
from strider_jax.metrics import StepResult as StepResult
from strider_jax.simulate import Solution as Solution
from strider_jax.simulate import simulate as simulate
from strider_jax.simulate import simulate_step as simulate_step

__version__ = "0.1.0"
from strider_jax.sweep import load as load  # noqa: E402
