"""Time laws: the demonstrations' timing along a contracting field's paths."""
