"""Old import path of :mod:`jspartan.data.generate` (the dataset generator), re-exported."""

from jspartan.data.generate import (  # noqa: F401
    TASKS,
    add_arguments,
    chunk_size,
    config_from_args,
    generate,
    open_output,
    run,
    scene_checksum,
)
