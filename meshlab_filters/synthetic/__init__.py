"""Synthetic Time-Varying-Mesh sequences with exact ground truth.

Demo data, test fixtures and benchmark set: a rigged body (procedural, or the
MakeHuman base mesh with the ``[makehuman]`` extra) is posed by a named
motion or by real motion capture (a BVH file, :mod:`.retarget_bvh`; two
short CMU clips ship with the package, :func:`shipped_clip`),
reconstructed like a multi-view studio (visual hull of K camera
silhouettes, marching cubes, smoothing, decimation, noise) and written with
per-vertex part labels, joints, part rotations and markers.

Use :func:`generate_frame` for one frame in memory and
:func:`generate_sequence` to write a sequence folder (see ``docs/SYNTHETIC.md``).

Arrays only (:mod:`meshlab_filters.model`), never pymeshlab, except
:func:`generate_sequence`, which writes PLY files through
:mod:`meshlab_filters.meshlab.adapter` (pymeshlab on first use). The names
below are imported at once (they cost little beyond numpy), so that
``generate_sequence`` here is always the function, whatever the import order
(the module is ``importlib.import_module("meshlab_filters.synthetic.generate_sequence")``).
"""
from __future__ import annotations

from meshlab_filters.synthetic.generate_sequence import (BODIES, BVH_MOTION, PHANTOM_DISTANCE, SyntheticFrame, frame_stem,  # noqa: F401
                                generate_frame, generate_sequence, get_body, up_rotation)
from meshlab_filters.synthetic.motions import MOTIONS, motion_pose, pose_from_angles  # noqa: F401
from meshlab_filters.synthetic.pose_and_skin import Pose, RiggedBody, forward_kinematics, skin_vertices  # noqa: F401
from meshlab_filters.synthetic.read_bvh import BvhClip, read_bvh, shipped_clip  # noqa: F401

__all__ = ["generate_frame", "generate_sequence", "SyntheticFrame", "MOTIONS", "BODIES", "PHANTOM_DISTANCE",
           "get_body", "frame_stem", "up_rotation", "motion_pose", "pose_from_angles", "Pose", "RiggedBody",
           "forward_kinematics", "skin_vertices", "BVH_MOTION", "BvhClip", "read_bvh", "shipped_clip"]
