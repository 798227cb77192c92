"""Import a BVH with Blender's own importer, headless, and report what Blender made of it.

Run by tests/tracking/test_export.py as
``blender -b --factory-startup --python-exit-code 1 --python import_bvh.py -- RUN.bvh OUT.json SCALE``:
the armature's bone count, the action's and the scene's frame range and rate, and per frame
the world position (Blender's z-up metres) of every bone's head and of each leaf bone's tail.
"""

import builtins
import json
import sys

import bpy

bvh_path, out_path, scale = sys.argv[sys.argv.index("--") + 1:]
bpy.ops.wm.read_factory_settings(use_empty=True)
# Blender 3.4's importer opens the file with mode "rU", which Python 3.11 refuses (Debian
# runs that Blender on its Python 3.11); the "U" is dropped for the import only.
builtin_open = builtins.open
builtins.open = lambda file, mode="r", *args, **kwargs: builtin_open(file, mode.replace("U", ""), *args, **kwargs)
try:
    bpy.ops.import_anim.bvh(filepath=bvh_path, global_scale=float(scale), frame_start=1, use_fps_scale=False,
                            update_scene_fps=True, update_scene_duration=True, rotate_mode="NATIVE",
                            axis_forward="-Z", axis_up="Y")
finally:
    builtins.open = builtin_open
armature = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
scene = bpy.context.scene
action = armature.animation_data.action
first, last = (int(round(v)) for v in action.frame_range)
frames = {}
for f in range(first, last + 1):
    scene.frame_set(f)
    frames[f] = {
        "heads": {b.name: list(armature.matrix_world @ b.head) for b in armature.pose.bones},
        "tails": {b.name: list(armature.matrix_world @ b.tail) for b in armature.pose.bones if not b.children},
    }
with open(out_path, "w") as fh:
    json.dump({"bones": len(armature.data.bones), "action_range": [first, last],
               "scene_range": [scene.frame_start, scene.frame_end],
               "fps": scene.render.fps / scene.render.fps_base, "frames": frames}, fh)
