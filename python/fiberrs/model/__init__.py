"""The model layer: the parameters and their ranges, the errors, the flows, the wall, the
obstacle geometry, the cases and scenes, the rigid-rod and theory formulas, suspension
placement, the Rust system of a scene, the equilibrium shape and the RPY kernel functions.
It imports nothing of fiberrs but :mod:`fiberrs._core` (docs/development.md, "Layers")."""
