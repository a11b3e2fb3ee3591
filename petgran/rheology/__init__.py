"""The Drucker-Prager rheology (§3): the pointwise law, its compiled kernels, and the law at the owned constraint points."""
