"""The kernel: what every layer may import, and which imports nothing else of ours.

Frames and wheel states with the camera and base ports (`interfaces`), planar poses (`poses`), a differential
base's config and kinematics (`wheel_base`), a camera's config and mount (`camera_config`), the real or simulated
clock (`clock`), the config engine (`validation`) and signal handling around the safe stop (`interrupts`).
"""
