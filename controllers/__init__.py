"""motionlab controllers."""
