# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.7
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Playing primitives on Baxter
#
# A learned primitive is a velocity field in task space. This tutorial plays one on a
# simulated Baxter arm, in closed loop, and checks what the robot side promises:
#
# 1. the Baxter model (Pinocchio, example-robot-data), one arm, its limits;
# 2. a field: a LASA handwriting primitive drawn on a table, the pen held vertical;
# 3. the control loop at 100 Hz: kinematics, field, IK step (a small QP within the limits);
# 4. a 10 cm push and a goal change during playback, with no re-planning;
# 5. offline execution: the joint path time-parameterised by toppra;
# 6. a pose primitive learned from recorded gripper poses, played the same way: the tick runs
#    its timed rollout, which the gripper follows;
# 7. the meshcat scene saved as one HTML file that plays in a browser without a server.
#
# Units: metres, radians, seconds. Every claim is an `assert`.

# %%
import shutil
import tempfile
from pathlib import Path

import numpy as np

import cdsp
from cdsp.datasets.lasa import load_lasa
from cdsp.learn.pose import fit_pose
from cdsp.spaces import quaternion as quat
from robots import (
    BaxterArm,
    GoalChange,
    HeldOrientation,
    PlanarField,
    Push,
    TaskSpaceField,
    play,
    reach,
    retime,
)
from robots.demos.draw import pen_quaternion

# %% [markdown]
# ## 1. The arm
# `BaxterArm("right")` keeps the 7 joints of the right arm (s0 s1 e0 e1 w0 w1 w2) and locks
# the head and the other arm. Limits come from the URDF; the acceleration limits (which the
# URDF lacks) are documented defaults.

# %%
arm = BaxterArm("right")
limits = arm.limits
print(arm, limits.names)
print("velocity limits [rad/s]", limits.velocity, "acceleration limits [rad/s^2]", limits.acceleration)
position, orientation = arm.forward_kinematics(arm.neutral)
print("untucked gripper at", position.round(3), "m")
assert arm.model.nq == 7 and limits.violations(arm.neutral) == []

# %% [markdown]
# ## 2. A field to play
# The Sshape primitive is learned in mm on the LASA demonstrations. `PlanarField` puts it on
# a table plane 10 cm below Baxter's base frame, 20 cm wide; `HeldOrientation` adds a
# proportional term that keeps the pen vertical. Any object with `twist(position,
# quaternion)`, `goal_position`, `goal_quaternion` and `with_goal` is a `TaskSpaceField`.

# %%
demos = load_lasa("Sshape")
primitive = cdsp.fit(demos, n_components=(8,), refine=False)  # a quick fit for the tutorial
points = np.concatenate([d.x for d in demos])
scale = 0.2 / np.ptp(points, axis=0).max()  # metres per mm
axes = np.array([[0.0, 1.0], [-1.0, 0.0], [0.0, 0.0]])  # data x -> the robot's right, data y -> forward
origin = np.array([0.68, -0.28, -0.10]) - scale * axes @ (points.min(axis=0) + points.max(axis=0)) / 2
plane = PlanarField(primitive, origin, axes, scale=scale)
pen = pen_quaternion(arm)  # the untucked orientation, turned so the gripper's z axis points down
field = HeldOrientation(plane, pen)
assert isinstance(field, TaskSpaceField)
print("goal on the table:", field.goal_position.round(3))

# %% [markdown]
# ## 3. The control loop
# First move the pen to the drawing's start (`reach`: a proportional point-to-point field
# through the same loop), then play the field. Every tick is recorded.

# %%
start = reach(arm, plane.to_world(demos[0].start), pen)
assert start.converged, start.message
report = play(arm, field, start.q[-1])
print(report.summary())
assert report.converged
assert report.limit_violations(atol=0.0) == []  # positions and velocities, every tick
assert report.final_position_error < 5e-3 and report.final_orientation_error < 0.02
height = (report.position - origin) @ np.cross(axes[:, 0], axes[:, 1])  # off the table plane [m]
print(f"the pen stays within {1e3 * np.abs(height).max():.2f} mm of the table")
assert np.abs(height).max() < 2e-3

# %% [markdown]
# ## 4. A push and a goal change
# The push displaces the gripper by 10 cm (a sudden joint displacement); the goal change
# moves the end point on the table. The field is evaluated at the measured pose each tick,
# so neither needs re-planning.

# %%
pushed = play(arm, field, start.q[-1], events=[Push(1.5, gripper_displacement=[0.0, 0.06, 0.08])])
moved = play(arm, field, start.q[-1], events=[GoalChange(1.5, position=field.goal_position + [0.04, -0.04, 0.0])])
for name, run in (("push", pushed), ("goal change", moved)):
    print(f"{name:12s}", run.events, run.summary())
    assert run.converged and run.limit_violations(atol=0.0) == []
    assert run.final_position_error < 5e-3 and run.final_orientation_error < 0.02
assert np.linalg.norm(moved.position[-1] - field.goal_position) > 0.05  # it went to the new goal

# %% [markdown]
# ## 5. Offline execution with toppra
# The playback's joint path, time-parameterised under the velocity and acceleration limits:
# the fastest trajectory along the same path.

# %%
retimed = retime(report.q, limits, sample_dt=1e-3)
print(f"toppra: {retimed.duration:.2f} s (closed loop: {report.duration:.2f} s)")
assert np.all(np.abs(retimed.qdot) <= limits.velocity * (1 + 1e-9))
assert np.all(np.abs(retimed.qddot) <= limits.acceleration * (1 + 1e-9))
assert np.allclose(retimed.q[-1], report.q[-1], atol=1e-9)

# %% [markdown]
# ## 6. A pose primitive from recorded poses
# `cdsp.learn.pose.fit_pose` learns position and orientation primitives from pose demonstrations;
# the result is a `TaskSpaceField` as it is. The recordings shipped with the demos are
# synthetic (`demos/record_tasks.py` drives the simulated arm through the task).

# %%
from robots.demos.pose_task import DATA_DIR, read_demonstrations  # noqa: E402

pose_demos = read_demonstrations(DATA_DIR / "pick_and_place.npy", None, 10.0)
pose_primitive = fit_pose(pose_demos, n_components=(8,), refine=False)
pose_start = reach(arm, pose_demos[0].start_position, pose_demos[0].start_quaternion)
turned = quat.multiply(quat.from_rotation_vector([0.0, 0.0, 0.1]), pose_primitive.goal_quaternion)
pose_run = play(arm, pose_primitive, pose_start.q[-1], events=[GoalChange(1.5, quaternion=turned)])
print(pose_run.summary())
assert pose_run.converged and pose_run.limit_violations(atol=0.0) == []
assert pose_run.final_orientation_error < 0.02

# %% [markdown]
# The tick runs the same timed primitive as `rollout`: it asks for the twist that takes the
# measured pose to where the rollout goes in one step from it (the time law's phase moves with
# the tick; a push or a goal change restarts it as in a rollout). Against the offline rollout
# from the same start, with the same goal change, the gripper stays within a few millimetres;
# the untimed field (`timed=False`, `--untimed-field`) takes its own course.

# %%
offline = pose_primitive.rollout(pose_run.position[0], pose_run.quaternion[0], pose_run.dt, len(pose_run.t) - 1,
                                 goal_changes={150: (None, turned)})  # fmt: skip
untimed = play(arm, pose_primitive, pose_start.q[-1], events=[GoalChange(1.5, quaternion=turned)], timed=False)
m = min(len(untimed.t), len(offline.t))
gap = np.linalg.norm(pose_run.position - offline.position, axis=1).max()
gap_untimed = np.linalg.norm(untimed.position[:m] - offline.position[:m], axis=1).max()
angle = np.max(quat.distance(pose_run.quaternion, offline.quaternion))
print(f"timed tick: {1e3 * gap:.1f} mm and {angle:.4f} rad from the rollout; untimed field: {1e3 * gap_untimed:.0f} mm")
assert pose_run.timed and not untimed.timed and gap < 5e-3 < gap_untimed

# %% [markdown]
# ## 7. The scene as one HTML file
# The file holds meshcat's viewer and every command (robot meshes simplified to a face
# budget, the demonstrations and reproductions as lines, the goal frame, the animation).

# %%
from robots.scenarios import write_scene  # noqa: E402

folder = Path(tempfile.mkdtemp())
html = write_scene(arm, {"playback": report, "push": pushed, "goal_change": moved}, folder / "draw.html",
                   demonstrations=[plane.to_world(d.x) for d in demos], approach=start, max_faces=800)  # fmt: skip
size = html.stat().st_size
print(f"{html} ({size / 1e6:.1f} MB)")
assert size < 20 * 1024 * 1024
shutil.rmtree(folder)
