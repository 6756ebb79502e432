"""A package that registers nothing, computes nothing and sets no limit on dt, for tests
that need a package with one hook of their own (subclass it and override that hook)."""

import math

import spheral as sph


class NoOpPackage(sph.Physics):
    def register_state(self, db, state):
        pass

    def register_derivatives(self, db, derivs):
        pass

    def evaluate_derivatives(self, t, dt, db, state, derivs):
        pass

    def dt(self, db, state, derivs, t):
        return math.inf, "no vote"
