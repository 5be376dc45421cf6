"""The PyBullet world of the rig, its sim backends of the device interfaces, and device emulators."""
