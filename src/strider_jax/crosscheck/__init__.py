"""MuJoCo cross-checks of the planar model (issue 6).

* :mod:`.mjcf_planar` / :mod:`.planar`: the pinned planar four-link chain as MJCF, rolled
  out in MuJoCo C (float64) and in MJX (vmapped, f32/f64), compared with the JAX model
  in zero-order-hold mode.
* :mod:`.mjcf_tripod` / :mod:`.tripod`: the whole three-legged robot in 3D with feet in
  frictional contact with a floor, released by the same start rule; a per-design report
  of what the planar assumptions hide (stance slip, the swing foot's ground time).
* :mod:`.render`: images and videos of the 3D step (needs an OpenGL backend).
* :mod:`.designs`: design sets (the paper's box, random perturbations).

Importing this package does not import mujoco; the submodules import it where used.
"""

from strider_jax.crosscheck.designs import PAPER_BOX as PAPER_BOX
from strider_jax.crosscheck.designs import paper_box_designs as paper_box_designs
from strider_jax.crosscheck.designs import perturbed_designs as perturbed_designs
from strider_jax.crosscheck.mjcf_planar import planar_mjcf as planar_mjcf
from strider_jax.crosscheck.mjcf_planar import planar_model as planar_model
from strider_jax.crosscheck.mjcf_tripod import TripodOptions as TripodOptions
from strider_jax.crosscheck.mjcf_tripod import tripod_mjcf as tripod_mjcf
from strider_jax.crosscheck.mjcf_tripod import tripod_model as tripod_model
from strider_jax.crosscheck.planar import ANGLE_TOL_C as ANGLE_TOL_C
from strider_jax.crosscheck.planar import PlanarCrosscheck as PlanarCrosscheck
from strider_jax.crosscheck.planar import control_hold_study as control_hold_study
from strider_jax.crosscheck.planar import crosscheck_planar as crosscheck_planar
from strider_jax.crosscheck.planar import rollout_c as rollout_c
from strider_jax.crosscheck.planar import rollout_mjx as rollout_mjx
from strider_jax.crosscheck.tripod import TripodCrosscheck as TripodCrosscheck
from strider_jax.crosscheck.tripod import crosscheck_tripod as crosscheck_tripod
from strider_jax.crosscheck.tripod import rollout_tripod_c as rollout_tripod_c
from strider_jax.crosscheck.tripod import rollout_tripod_mjx as rollout_tripod_mjx
from strider_jax.crosscheck.tripod import tripod_step as tripod_step

__all__ = [
    "PAPER_BOX",
    "paper_box_designs",
    "perturbed_designs",
    "planar_mjcf",
    "planar_model",
    "ANGLE_TOL_C",
    "PlanarCrosscheck",
    "control_hold_study",
    "crosscheck_planar",
    "rollout_c",
    "rollout_mjx",
    "TripodOptions",
    "tripod_mjcf",
    "tripod_model",
    "TripodCrosscheck",
    "crosscheck_tripod",
    "rollout_tripod_c",
    "rollout_tripod_mjx",
    "tripod_step",
]
