"""Demonstration data sets: the LASA handwriting motions."""

from cdsp.datasets.lasa import LASA_SHAPES, load_lasa, resolve_shapes

__all__ = ["LASA_SHAPES", "load_lasa", "resolve_shapes"]
