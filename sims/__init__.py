"""sims: the MJX peg-and-ring simulator (scene, env, operators, labels, renderer, datasets)."""

import contextlib
import io

# mujoco-mjx prints "Failed to import warp" to stdout when the optional Warp backend is
# missing (always, on CPU); importing it here once, quietly, keeps `--json` output clean.
with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx as _mjx  # noqa: F401
