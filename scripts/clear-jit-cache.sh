#!/usr/bin/env bash
# Drops numba's compiled-kernel cache beside the code. Not needed after an edit: the cache is
# stamped with the kernel sources' content (shared/lightnet/sampling/kernel_cache.py); this frees
# the disk and forces a cold start (for timing one).
cd "$(dirname "$0")/.." && find shared -name '*.nbi' -delete -o -name '*.nbc' -delete
