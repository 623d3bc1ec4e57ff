"""MuJoCo's messages as one-line warnings on stderr, never a log file in the current folder.

Installed when `tripteron_rps.engines.mujoco_engine` is imported, so whenever MuJoCo is used
through the project; the callbacks are global to the process.
"""

from __future__ import annotations

import sys

import mujoco

_WARNED = set()  # MuJoCo warning texts already printed by this process


def _warning(message):
    """MuJoCo's warning callback: one ``warning: mujoco: MESSAGE`` line on stderr.

    A text is printed once per process (MuJoCo repeats a warning at every call that meets its
    condition; its trailing "Time = ..." is dropped for this).
    """
    text = " ".join(str(message).split(" Time = ")[0].split())
    if text not in _WARNED:
        _WARNED.add(text)
        sys.stderr.write(f"warning: mujoco: {text}\n")


def install_log_handler():
    """Route MuJoCo's messages away from the raw terminal and the current folder.

    Warnings go to `_warning` (`mujoco.set_mju_user_warning`, which replaces MuJoCo's default
    processing: its ``WARNING: ...`` console line and its MUJOCO_LOG.TXT in the current
    folder), and the default log handler writes no file (``MjLogConfig.logto_file``).
    """
    mujoco.set_mju_user_warning(_warning)
    config = mujoco.MjLogConfig.get()
    config.logto_file = False
    config.set()


install_log_handler()
