"""motionlab tests."""
