"""Ch. 7-8 observers: not yet implemented."""
