# §V-B1: min ||w ∘ q||², w = (4, 2, 1); random targets in the upper half disc.
name: arm3_weighted
robot: arm3
