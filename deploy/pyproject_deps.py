"""Print the dependencies of pyproject.toml, one per line, for a pip requirements file.

The base image installs them in a layer of their own, before the code is copied, so editing the
code does not reinstall numpy, numba and the rest. Usage: python pyproject_deps.py pyproject.toml
"""

import sys
import tomllib

with open(sys.argv[1], "rb") as f:
    project = tomllib.load(f)["project"]
# The images run every role (workers, coordinator): the extras cluster, client and api as well
# (their references to lightnet[...] itself are those extras, listed here already).
extras = project.get("optional-dependencies", {})
deps = project["dependencies"] + [d for e in ("cluster", "client", "api") for d in extras.get(e, [])
                                  if not d.startswith("lightnet[")]
print("\n".join(deps))
