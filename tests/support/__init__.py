"""Test support code: a UR controller emulator and helpers to run it.

``rtde_emulator`` is a standalone, standard-library-only script that speaks enough of
the Universal Robots RTDE protocol (version 2) for the real ``ur_rtde`` client: it
replays scripted TCP trajectories, or (control mode) runs ``controller`` — an emulated
UR5e (``ur_kinematics``) that ur_rtde's own ``RTDEControlInterface`` drives through the
dashboard server, the script port and the control script's register protocol.
``emulator_process`` starts it as a separate process for a test and cleans up.
"""
