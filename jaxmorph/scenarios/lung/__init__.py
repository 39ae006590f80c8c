"""Lung-bud experiments of the thesis, chapter 5: :mod:`.geometry` (the mesenchyme ROI and the
epithelial shell on one lattice), :mod:`.pattern` (the flux pattern), :mod:`.model` (transport →
flux → growth → shell equilibrium, differentiable) and :mod:`.run` (the ``jaxmorph lung`` study)."""
