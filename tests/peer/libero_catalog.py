"""Dump LIBERO's object registry, to check src/scene/libero/catalog.rs against.

    target/libero-venv/bin/python tests/peer/libero_catalog.py OUT.json

For each registered category: the asset file (relative to LIBERO's assets), the joints it is
loaded with and whether collision geoms are duplicated; or the error its construction raises
(categories whose files LIBERO-PRO does not publish).
"""

import inspect
import json
import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

from libero.libero import get_libero_path  # noqa: E402
from libero.libero.envs.base_object import OBJECTS_DICT  # noqa: E402
from robosuite.models.objects import MujocoXMLObject  # noqa: E402


def construct(key, cls):
    name = inspect.signature(cls).parameters.get("name")
    if name is None or name.default is not inspect.Parameter.empty:
        return cls()
    return cls(name=key)


def main():
    root = os.path.abspath(get_libero_path("assets"))
    out = {}
    for key, cls in sorted(OBJECTS_DICT.items()):
        try:
            obj = construct(key, cls)
        except Exception as e:  # a category whose files are not published
            out[key] = {"error": f"{type(e).__name__}: {str(e)[:100]}"}
            continue
        if isinstance(obj, MujocoXMLObject):
            out[key] = {
                "file": os.path.relpath(obj.file, root),
                "joints": obj.joint_specs,
                "dup": obj.duplicate_collision_geoms,
            }
        else:
            out[key] = {"kind": type(obj).__mro__[1].__name__}
    with open(sys.argv[1], "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
