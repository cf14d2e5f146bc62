"""motionlab scenes."""
