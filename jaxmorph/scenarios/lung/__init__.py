"""Lung-bud experiments of the thesis, chapter 5."""
