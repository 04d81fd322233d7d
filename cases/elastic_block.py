"""A free elastic vibration of the unit box: the throughput benchmark's scene.

The box is filled with material and given the velocity of its lowest mode with roller
faces, v_a = V sin(pi X_a) (one component per direction); nothing but P2G/G2P and the
material runs, so a step costs what the MPM core costs.
"""

from __future__ import annotations

import numpy as np

from petscmpm.case import Case
from petscmpm.grid import FACES
from petscmpm.options import Option

OPTIONS = (Option("block_velocity", "real", 0.1, "velocity amplitude V [m/s]", minimum=0.0),)


class ElasticBlock(Case):
    name = "elastic_block"
    prefix = "block_"
    dims = (1, 2, 3)
    default_material = "linear_elastic"

    def __init__(self, reader, dim):
        super().__init__(reader, dim)
        reader.declare(*OPTIONS)
        self.V = reader.get("block_velocity")

    def boundary_conditions(self):
        return {f: "roller" for f in FACES[: 2 * self.dim]}

    def initialize(self, sim):
        with sim.particles.access("x", "v") as (x, v):
            v[:] = self.V * np.sin(np.pi * x)
