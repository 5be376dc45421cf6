"""Device interfaces (gripper, tactile sensor, camera, arm), the rig that bundles them, and the backend registry."""
