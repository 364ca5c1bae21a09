"""Print the dependencies of pyproject.toml, one per line, for a pip requirements file.

The base image installs them in a layer of their own, before the code is copied, so editing the
code does not reinstall numpy, numba and the rest. Usage: python pyproject_deps.py pyproject.toml
"""

import sys
import tomllib

with open(sys.argv[1], "rb") as f:
    project = tomllib.load(f)["project"]
print("\n".join(project["dependencies"]))
