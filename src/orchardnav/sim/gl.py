"""MuJoCo's OpenGL backend, chosen before `mujoco` is first imported.

MuJoCo reads ``MUJOCO_GL`` once, when `mujoco` is imported (``mujoco.gl_context``), and its EGL
backend refuses a ``PYOPENGL_PLATFORM`` other than ``egl``. ``orchardnav.sim``'s ``__init__`` calls
`configure` first: every module that imports `mujoco` is a sub-module of ``orchardnav.sim``, and a
sub-module is only ever imported after its package. The variables it sets are inherited by the
processes started after it (spawned rollout workers), which then keep them as the user's.

The rules, in order:

1. ``MUJOCO_GL`` already set (non-empty): kept as it is.
2. A display (``DISPLAY`` or ``WAYLAND_DISPLAY``): MuJoCo's own default (glfw, a window) is left alone.
3. No display: ``egl`` if an EGL device display initialises, probed with the calls MuJoCo's EGL
   backend makes (``eglQueryDevicesEXT`` → ``eglGetPlatformDisplayEXT`` → ``eglInitialize``, in
   ``mujoco/egl/__init__.py``); otherwise ``osmesa`` (software rendering).

``PYOPENGL_PLATFORM`` is set to match when it is unset. Only Linux has ``egl`` and ``osmesa``;
elsewhere nothing is changed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
from collections.abc import Callable, MutableMapping
from dataclasses import dataclass

_EGL_PLATFORM_DEVICE_EXT = 0x313F  # EGL_EXT_platform_device
_MAX_DEVICES = 32
# PyOpenGL's platform for each MuJoCo backend that renders through PyOpenGL.
_PYOPENGL_PLATFORM = {"egl": "egl", "osmesa": "osmesa", "glx": "glx"}


@dataclass(frozen=True)
class GLChoice:
    """The backend MuJoCo renders with in this process, and why."""

    backend: str
    """``MUJOCO_GL``'s value (``egl``, ``osmesa``), or MuJoCo's default when it is left unset (``glfw``)."""
    reason: str
    """One line: which rule chose it."""


def probe_egl() -> str | None:
    """Try to initialise an EGL device display, as MuJoCo's EGL backend will.

    The display is left initialised: EGL does not count initialisations, so terminating it would
    also end a display MuJoCo's renderers already use in this process (the same device, the same
    handle), and their next frame would fail.

    Plain ctypes, no PyOpenGL or MuJoCo import: tens of milliseconds.

    Returns:
        None when one device display initialised, else why none did.
    """
    try:
        egl = ctypes.CDLL("libEGL.so.1")
    except OSError:
        name = ctypes.util.find_library("EGL")
        if name is None:
            return "libEGL not found"
        try:
            egl = ctypes.CDLL(name)
        except OSError as e:
            return f"libEGL did not load: {e}"
    try:
        egl.eglGetProcAddress.restype = ctypes.c_void_p
        egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
        query_ptr = egl.eglGetProcAddress(b"eglQueryDevicesEXT")
        display_ptr = egl.eglGetProcAddress(b"eglGetPlatformDisplayEXT")
        if not query_ptr or not display_ptr:
            return "EGL has no device extensions (eglQueryDevicesEXT, eglGetPlatformDisplayEXT)"
        query_devices = ctypes.CFUNCTYPE(
            ctypes.c_uint, ctypes.c_int, ctypes.POINTER(ctypes.c_void_p), ctypes.POINTER(ctypes.c_int)
        )(query_ptr)
        get_display = ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p)(
            display_ptr
        )
        int_p = ctypes.POINTER(ctypes.c_int)
        egl.eglInitialize.restype = ctypes.c_uint
        egl.eglInitialize.argtypes = [ctypes.c_void_p, int_p, int_p]

        devices = (ctypes.c_void_p * _MAX_DEVICES)()
        count = ctypes.c_int(0)
        if not query_devices(_MAX_DEVICES, devices, ctypes.byref(count)) or count.value < 1:
            return "no EGL devices"
        for i in range(count.value):
            display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[i], None)
            if not display:
                continue
            major, minor = ctypes.c_int(), ctypes.c_int()
            if egl.eglInitialize(display, ctypes.byref(major), ctypes.byref(minor)):
                return None
        return f"eglInitialize failed on all {count.value} EGL device(s)"
    except (AttributeError, OSError, TypeError) as e:
        return f"EGL probe failed: {e}"


def choose_backend(
    environ: MutableMapping[str, str] | None = None, probe: Callable[[], str | None] | None = None
) -> GLChoice:
    """Which backend MuJoCo should use, by the module's rules; changes nothing.

    Args:
        environ: the environment to read; ``os.environ`` by default.
        probe: the EGL check (`probe_egl` by default): None when EGL works, else why not.
    """
    env = os.environ if environ is None else environ
    user = env.get("MUJOCO_GL", "").strip()
    if user:
        return GLChoice(user.lower(), f"MUJOCO_GL={user} set in the environment")
    if not sys.platform.startswith("linux"):
        default = "cgl" if sys.platform == "darwin" else "glfw"
        return GLChoice(default, f"MuJoCo's default on {sys.platform}")
    display = env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")
    if display:
        return GLChoice("glfw", f"display {display}: MuJoCo's default (glfw)")
    failure = (probe or probe_egl)()
    if failure is None:
        return GLChoice("egl", "no display; an EGL device display initialised")
    missing = "" if ctypes.util.find_library("OSMesa") else "; no libOSMesa either: rendering will fail"
    return GLChoice("osmesa", f"no display and no EGL ({failure}): software rendering{missing}")


_chosen: GLChoice | None = None


def configure(environ: MutableMapping[str, str] | None = None) -> GLChoice:
    """Choose the backend and set ``MUJOCO_GL`` and ``PYOPENGL_PLATFORM`` for it where they are unset.

    Call before `mujoco` is imported; a later call changes nothing MuJoCo has already read.

    Args:
        environ: the environment to read and update; ``os.environ`` by default.

    Returns:
        The choice, also kept for `selected`.
    """
    global _chosen
    env = os.environ if environ is None else environ
    choice = choose_backend(env)
    if choice.backend in ("egl", "osmesa") and not env.get("MUJOCO_GL", "").strip():
        env["MUJOCO_GL"] = choice.backend
    platform = _PYOPENGL_PLATFORM.get(choice.backend)
    if platform and not env.get("PYOPENGL_PLATFORM"):
        env["PYOPENGL_PLATFORM"] = platform
    if environ is None:
        _chosen = choice
    return choice


def selected() -> GLChoice:
    """The choice `configure` made for this process (made now if it has not run)."""
    return _chosen if _chosen is not None else configure()
