"""Event-triggered Kuramoto oscillators, an etswarm model plug-in (docs/models.md; not in the dissertation).

theta_i' = omega + u_i, u_i = k sum_{j in N_i} sin(theta_hat_j - theta_i); every agent predicts each phase
it holds as theta_hat' = omega and broadcasts its own when |theta_hat_i - theta_i| > c. The error is each
phase's distance to the circular mean."""
import math

import numpy as np
from etswarm.contracts import fields as f
from etswarm.contracts.messages import Broadcast
from etswarm.contracts.model import ModelBase


class Oscillator:
    def __init__(self, i, omega, k, c, dt):
        self.id, self.omega, self.k, self.c, self.dt = i, omega, k, c, dt
        self.hat, self.seen, self.seq, self.sample, self.stale = {}, {}, 0, -1, 0

    def sense(self, sample, state, fed_states, neighbours, *, allow_gap=False):
        for j in self.hat:  # the model of every phase held: theta_hat' = omega
            self.hat[j] += self.omega * self.dt * (sample - self.sample)
        self.sample, self.theta, self.neighbours = sample, float(state[0]), neighbours
        if sample > 0 and abs(self.hat[self.id] - self.theta) <= self.c:
            return []
        self.hat[self.id], self.seq = self.theta, self.seq + 1
        return [Broadcast(self.id, sample, self.seq - 1, "trigger" if sample else "initial", np.array([self.theta]))]

    def receive(self, delivery):
        b = delivery.broadcast
        if b.sender not in self.neighbours or self.seen.get(b.sender, -1) >= b.seq:
            self.stale += 1
            return False
        self.seen[b.sender] = b.seq
        self.hat[b.sender] = float(b.state[0]) + self.omega * self.dt * delivery.delay
        return True

    def control(self):
        return np.array([self.k * sum(math.sin(self.hat[j] - self.theta) for j in self.neighbours if j in self.hat)])


class Phases:  # a held input makes theta' constant over a sample: one Euler step is exact
    def __init__(self, x0, omega, dt):
        self.theta, self.omega, self.dt, self.input_size = {i: float(x[0]) for i, x in x0.items()}, omega, dt, 1

    def states(self):
        return {i: np.array([t]) for i, t in self.theta.items()}

    def step(self, inputs):
        for i in self.theta:
            self.theta[i] += self.dt * (self.omega + float(inputs[i][0]))


class Kuramoto(ModelBase):
    name, tables, state_dimension = "kuramoto", ("oscillators", "trigger"), 1

    def parse(self, raw, followers, out):
        osc = f.table(raw, "oscillators", "", out, required=True) or {}
        trig = f.table(raw, "trigger", "", out, required=True) or {}
        f.check_keys(osc, "oscillators", {"omega", "coupling"}, {"omega", "coupling"}, out)
        f.check_keys(trig, "trigger", {"c"}, {"c"}, out)
        pos = {"check": lambda v: v > 0, "expected": "a positive number"}
        return f.number(osc, "omega", "oscillators", out), f.number(osc, "coupling", "oscillators", out, **pos), f.number(trig, "c", "trigger", out, **pos)

    def agents(self, s, configs):
        return {c["id"]: Oscillator(c["id"], *s.params, s.dt) for c in configs}

    def plant(self, s):
        return Phases(s.initial_states(), s.params[0], s.dt)

    def metric(self, s):
        return self

    def errors(self, states, graph):  # the metric: distance of each phase to the circular mean
        mean = np.angle(sum(np.exp(1j * x[0]) for x in states.values()))
        return {i: abs(math.remainder(float(x[0]) - mean, 2 * math.pi)) for i, x in states.items()}

    def describe(self, s, design):
        return {"objective": "synchrony", "trigger": {"rule": "phase drift > c", "c": s.params[2]}}
