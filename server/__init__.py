"""The real-time service around the twin."""
