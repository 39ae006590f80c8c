"""Figures (optional matplotlib extra, imported lazily): deformed shapes over the undeformed
outline, tension blue / compression red. See :mod:`jaxmorph.plot.figures`."""

from jaxmorph.plot.figures import plot_section, plot_sections, plot_tube, rigid_align, stress_norm

__all__ = ["plot_section", "plot_sections", "plot_tube", "rigid_align", "stress_norm"]
