"""The robot config's `depth.sim_error` section: the simulated depth and normal networks' error model
(`mocks/sim_perception.py`), apart from them so that reading a config imports no OpenCV."""

from __future__ import annotations

from agent.kernel.validation import section, spec


@section
class SimDepthErrorConfig:
    """Scale and spatial error of the simulated depth network, angular error of the simulated normal network."""

    scale_sigma: float = spec(0.15, ge=0, le=1, doc="per-image multiplicative depth scale error, one sigma")
    spatial_sigma: float = spec(0.10, ge=0, le=1, doc="smooth spatial relative depth error, one sigma")
    spatial_scale_px: float = spec(80.0, gt=0, le=8192, doc="correlation length of the spatial error, pixels")
    normal_sigma_deg: float = spec(15.0, ge=0, le=90, doc="angular error of the simulated normal network")
