"""Demonstration data sets: the LASA handwriting motions."""

from cdsp.datasets.lasa import LASA_SHAPES, load_lasa

__all__ = ["LASA_SHAPES", "load_lasa"]
