"""The thesis's experiments, above the physics they use: :mod:`.verification` (chapter 3, exact
answers), :mod:`.stomach` (chapter 4: the 3D tube and the 2D section), :mod:`.lung` (chapter 5:
morphogen flux and the epithelial shell) and :mod:`.shells` (the shell obstacle course of
``shared/design/SHELL.md``). Each builds problems from the engine and returns plain records; the
studies run through :mod:`jaxmorph.study`."""
