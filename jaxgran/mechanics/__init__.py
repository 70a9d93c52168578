"""Layer 3: the computed solid mechanics of the granular bulk: constitutive laws and return
mapping, the Lagrangian step on nodes and cells, grid contact with rigid bodies, the Eulerian
remap, and :class:`~jaxgran.mechanics.granular.GranularMechanics` (a Motion)."""
