"""Solvers layer: Cadoux's fixed point (Alg. 1), the TAO inner solver, Anderson mixing, the interior-point baseline."""
