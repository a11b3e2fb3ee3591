"""petgran: nonsmooth simulation of dense granular flows (Daviet & Bertails-Descoubes 2016)."""
__version__ = "0.1.0"
