"""Built-in plugins of retarget_framework."""
