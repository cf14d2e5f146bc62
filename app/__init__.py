"""motionlab app."""
