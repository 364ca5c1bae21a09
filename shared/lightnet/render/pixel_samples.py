"""The random dimensions of a camera sample, keyed by (seed, pixel, sample).

spp samples fill a gx x gy grid of strata (gx = ceil(sqrt(spp))), jittered inside each stratum;
when spp is not gx*gy a per-pixel random toroidal shift (Cranley-Patterson) keeps every sample
uniform over the pixel, so the estimate stays unbiased for any spp. ``camera_kernels.camera_rays``
draws them; tests/oracles.py ``pixel_offsets`` is the numpy reference it is tested against.
"""

DIM_JITTER_X, DIM_JITTER_Y, DIM_SHIFT_X, DIM_SHIFT_Y = 0, 1, 2, 3
