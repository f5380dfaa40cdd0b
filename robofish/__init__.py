"""robofish: 3D dynamics of a fin-actuated robotic fish as composable causal blocks."""
__version__ = "0.1.0"
