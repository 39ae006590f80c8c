"""Lung-bud experiments of the thesis, chapter 5: :mod:`.geometry` (the ROI's dimensions),
:mod:`.meshes` (the mesenchyme ROI and the epithelial shell on one lattice, with the O-grid cap of
:mod:`.cap`), :mod:`.pattern` (the flux pattern), :mod:`.model` (transport → flux → growth →
shell equilibrium, differentiable), :mod:`.shape` (tip flattening), :mod:`.growth_steps`
(iterated growth) and :mod:`.run` (the ``jaxmorph lung`` study)."""
