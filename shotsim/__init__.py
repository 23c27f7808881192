"""shotsim core: the spray deposition model as jitted, vmapped JAX kernels (imports only jax and numpy)."""
from shotsim.model import DEFAULT_MODEL, SprayModel
from shotsim.params import PATH_TYPES, ParamError, SimSpec, TrajArrays, Trajectory, stack_arrays
from shotsim.scene import Scene, SceneError, load_scene, save_scene
from shotsim.device import DeviceScene, Layout, prepare, to_mesh_order
from shotsim.paths import PathVertices, Steps, path_vertices, resample
from shotsim.flow import flow_integral, flow_rate, step_volumes
from shotsim.kernel import deposit, deposit_dense, deposit_steps, face_increments
from shotsim.metrics import section_metrics, thickness_profile, post_shotcrete_vertices
from shotsim.simulate import BatchOutput, SimOutput, Simulator, simulate_many, simulate_one
from shotsim.objective import ObjectiveSpec, objective, phase_metrics, simulate_phases

__version__ = "0.1.0"

__all__ = [
    "DEFAULT_MODEL", "SprayModel", "PATH_TYPES", "ParamError", "SimSpec", "TrajArrays", "Trajectory",
    "stack_arrays",
    "Scene", "SceneError", "load_scene", "save_scene", "DeviceScene", "Layout", "prepare", "to_mesh_order",
    "PathVertices", "Steps", "path_vertices", "resample", "flow_integral", "flow_rate", "step_volumes",
    "deposit", "deposit_dense", "deposit_steps", "face_increments", "section_metrics", "thickness_profile",
    "post_shotcrete_vertices", "BatchOutput", "SimOutput", "Simulator", "simulate_many", "simulate_one",
    "__version__", "ObjectiveSpec", "objective", "phase_metrics", "simulate_phases",
]
