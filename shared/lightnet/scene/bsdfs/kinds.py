"""Material kind codes and the layout of a material's parameter row.

The first three codes are the ones lightnet always had (diffuse, mirror, dielectric): their
images stay bit-identical because every op keeps drawing them by its own code paths
(``scene/bsdf_kernels.py``). The codes from ``CONDUCTOR`` on are drawn only through this
package's eval / sample / pdf kernels.
"""

from __future__ import annotations

DIFFUSE, MIRROR, DIELECTRIC = 0, 1, 2
CONDUCTOR, ROUGHCONDUCTOR, ROUGHDIELECTRIC, PLASTIC, PHONG, ROUGHPLASTIC = 3, 4, 5, 6, 7, 8
# Kinds at or above this code are drawn by the BSDF library only (ops that do not handle them
# refuse a scene holding one: lighting/facade.py via Scene.materials.library_kinds).
FIRST_LIBRARY_KIND = CONDUCTOR

NAMES = {DIFFUSE: "diffuse", MIRROR: "mirror", DIELECTRIC: "dielectric", CONDUCTOR: "conductor",
         ROUGHCONDUCTOR: "roughconductor", ROUGHDIELECTRIC: "roughdielectric", PLASTIC: "plastic",
         PHONG: "phong", ROUGHPLASTIC: "roughplastic"}
CODES = {v: k for k, v in NAMES.items()}

# Microfacet distributions (roughconductor, roughdielectric).
GGX, BECKMANN = 0, 1
DISTRIBUTIONS = {"ggx": GGX, "beckmann": BECKMANN}

# One float64 row per material (MaterialTable.params); what each slot means per kind:
COLOR_A = 0      # 0..2 diffuse reflectance (diffuse, plastic, phong: kd), specular reflectance (conductors)
COLOR_B = 3      # 3..5 eta (conductors), specular reflectance (plastic, phong: ks; roughdielectric: both lobes)
COLOR_C = 6      # 6..8 k (conductors)
ALPHA = 9        # microfacet roughness alpha (rough kinds)
ETA = 10         # interior / exterior index of refraction (dielectrics, plastic)
DIST = 11        # GGX or BECKMANN
EXPONENT = 12    # phong exponent
NONLINEAR = 13   # plastic: 1.0 for Mitsuba's nonlinear (colour-shifting) internal scattering
SPEC_WEIGHT = 14  # probability weight of the specular lobe when sampling (plastic, phong)
TWOSIDED = 15    # 1.0: the back side draws as the front (Mitsuba's twosided wrapper)
# roughplastic: its coating's transmittance at ROUGH_RES cosines in [0, 1], and the internal
# diffuse reflectance (computed once per material: roughplastic.rough_tables)
ROUGH_RES = 64
ROUGH_TABLE = 16
INTERNAL = ROUGH_TABLE + ROUGH_RES
N_PARAMS = INTERNAL + 1
