"""Run inside Blender's Python (the bpy venv), not by pytest: import one file, report every bone at every frame.

Usage: python blender_probe.py {usd|bvh} INPUT OUTPUT.json [FPS]
FPS (USD only) is applied after import, because Blender ignores a USD file's frame rate.
Writes JSON: the operator's result, scene fps and frame range, bone names, bone heads in world space per frame,
the mesh objects (with vertex counts and, per frame, the deformed bounding box), and the armature's world matrix.
"""
import json
import sys

import bpy


def main(mode: str, source: str, target: str, fps: float | None) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if mode == "usd":
        result = bpy.ops.wm.usd_import(filepath=source, import_skeletons=True, set_frame_range=True)
    else:
        result = bpy.ops.import_anim.bvh(filepath=source, axis_forward="-Z", axis_up="Y", rotate_mode="NATIVE",
                                         update_scene_fps=True, frame_start=1)
    scene = bpy.context.scene
    if fps is not None:
        scene.render.fps, scene.render.fps_base = int(round(fps)), 1.0
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    meshes = [o for o in scene.objects if o.type == "MESH"]
    report = {
        "result": sorted(result), "fps": scene.render.fps / scene.render.fps_base,
        "frame_start": scene.frame_start, "frame_end": scene.frame_end,
        "objects": [[o.name, o.type] for o in scene.objects], "bones": [], "heads": [], "mesh_bounds": [],
        "mesh_vertices": [len(o.data.vertices) for o in meshes],
        "actions": len(bpy.data.actions),
    }
    if armatures:
        arm = armatures[0]
        report["bones"] = [b.name for b in arm.pose.bones]
        action = arm.animation_data.action if arm.animation_data else None
        # The BVH importer keys the action but leaves the scene range at 1..250: walk the keyed range.
        first, last = (int(round(f)) for f in action.frame_range) if action else (scene.frame_start, scene.frame_end)
        report["action_range"] = [first, last]
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for frame in range(first, last + 1):
            scene.frame_set(frame)
            report["heads"].append([list(arm.matrix_world @ b.head) for b in arm.pose.bones])
            bounds = []
            for mesh in meshes:
                evaluated = mesh.evaluated_get(depsgraph)
                co = [mesh.matrix_world @ v.co for v in evaluated.data.vertices]
                bounds.append([[min(c[i] for c in co) for i in range(3)], [max(c[i] for c in co) for i in range(3)]])
            report["mesh_bounds"].append(bounds)
    with open(target, "w") as fh:
        json.dump(report, fh)


if __name__ == "__main__":
    argv = sys.argv[1:]
    main(argv[0], argv[1], argv[2], float(argv[3]) if len(argv) > 3 else None)
