"""Datasets: the HumanML3D loader, the built-in motion library, and simulator augmentation.

- ``simdiff.data.humanml3d``: ``HumanML3D(root, split)``, a torch Dataset over any folder in the HumanML3D layout
  (the real dataset, the built-in library, an augmented dataset with ``phi/``), with MDM's loader semantics.
- ``simdiff.data.library``: the procedurally generated, text-annotated motion library (``simdiff-dataset library``).
- ``simdiff.data.augment``: replays a dataset in the simulator under Earth or randomised gravity and wind
  (``simdiff-dataset augment``).
- ``simdiff.data.merge``: several folders as one (``simdiff-dataset merge``), e.g. augmentation runs made apart.
- ``simdiff.data.folder``: reading and writing the folder layout itself (shared by the three).

Submodules load lazily: importing ``simdiff.data`` costs nothing (torch is only needed by ``humanml3d``).
"""
