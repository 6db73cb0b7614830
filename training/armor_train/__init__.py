"""ARMOR workstation side: simulation, motion sources, expert data, the ACT policy, training,
export, evaluation and ``armor demo``. The armor-train distribution (training/pyproject.toml); it
depends on armor-runtime, which must never import it.

The kit simulates its sensors by ray casting and never draws with MuJoCo's OpenGL renderer, so
``MUJOCO_GL`` defaults to ``disable`` here, before anything imports mujoco. Otherwise ``import
mujoco`` loads pyGLFW, which starts a Python subprocess per candidate GLFW library to ask its
version: at every start of every process (the parent, the fork server), and a Ctrl-C that ends the
parent left that child printing a ``BrokenPipeError`` traceback. A user's own ``MUJOCO_GL`` wins."""

import os

os.environ.setdefault("MUJOCO_GL", "disable")

__version__ = "0.1.0"
