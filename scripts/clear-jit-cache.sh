#!/usr/bin/env bash
# Drops numba's compiled-kernel cache (it does not notice edits to kernels that others inline).
cd "$(dirname "$0")/.." && find shared -name '*.nbi' -delete -o -name '*.nbc' -delete
