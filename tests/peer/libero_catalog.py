import os, json, inspect
os.environ.setdefault("MUJOCO_GL","egl")
from libero.libero.envs.base_object import OBJECTS_DICT
from libero.libero import get_libero_path
from robosuite.models.objects import MujocoXMLObject
root=os.path.abspath(get_libero_path("assets"))
out={}
for key, cls in sorted(OBJECTS_DICT.items()):
    try:
        o=cls() if "name" not in inspect.signature(cls).parameters or inspect.signature(cls).parameters["name"].default is not inspect._empty else cls(name=key)
    except Exception as e:
        out[key]={"error":type(e).__name__+": "+str(e)[:100], "base":[b.__name__ for b in cls.__mro__[1:3]]}; continue
    if isinstance(o, MujocoXMLObject):
        out[key]={"file":os.path.relpath(o.file,root),"joints":o.joint_specs,"dup":o.duplicate_collision_geoms,"base":cls.__mro__[1].__name__}
    else:
        out[key]={"kind":type(o).__mro__[1].__name__}
json.dump(out,open("registry.json","w"),indent=1)
print(len(out))
