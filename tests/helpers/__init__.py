"""Helpers the tests share (and the benchmarks and scripts that import them): nothing here is a test.

pytest finds this package through ``pythonpath = ["tests"]`` (pyproject.toml), worker processes
through ``PYTHONPATH=<repo>/tests`` (``--import helpers.plugin_ops``), benchmarks through
bench/tests_on_path.py. Kept free of imports, so a worker importing the test ops loads only them.

- ``scene_docs``: the example scenes as documents, resized copies written to a folder, the paths
  of the checkout and the Mitsuba references beside it
- ``cluster``: embedded and cluster renders side by side, workers that know the test ops
- ``coordinator``: a real ``lightnet serve coordinator`` process, its event stream, embedded
  renders of a job to compare with
- ``jobs``: waiting for a job to end, draining the job queue
- ``plugin_ops``, ``leftover_ops``: test-only LightOps (imported by workers by module name)
- ``oracles``: plain numpy references of production kernels
- ``scaled_scenes``, ``hostile_cases``: scenes at another world scale; bad inputs for the CLI
"""
