#!/usr/bin/env python3
r"""Brian2 peer of hipponav's spiking core, for `hipponav bench core --brian2`.

It builds the paper's hippocampus + PPC network at gate level, the same one
hipponav builds by default (docs/model.md), with the same neuron and synapse
counts. It drives the network open loop through a navigation-like schedule
of memory operations, 1 ms per tick. Network construction, code generation
and compilation are timed apart from the runs. It also checks that every
recall reads back what was stored.

    python3 bench/brian2/memory_bench.py --grid N --ms TICKS --repeats R --json FILE

The last line of FILE is one JSON object; the Rust side reads
`ticks_per_s_best` from it. See bench/brian2/README.md.

The block diagram, as built below (docs/model.md):

    IL cue bits ---> DG (binary -> one-hot: NOT, OR and AND gates)
                      |
                      v
                    CA3cue ---STDP---> CA3cont <--- IL content
                      |                  |    \
                      v                  v     \  goal / step / crossroad
                    CA1 (one-hot -> binary) --> OL   \
                                                      v
    IL searching ---> PPC (InitDelay, Delay chain, Match, Inh) ---> PPC outputs

Neuron model: the sPyNNaker per-tick update of IF_curr_exp, written as
explicit difference equations in a run_regularly block. A Brian2 ODE would
not give the same spikes. Synaptic delay: a sPyNNaker delay of d ticks is a
Brian2 delay of (d - 1) ms. Brian2 delivers on_pre effects in the
'synapses' slot, after that step's state update, so they are integrated one
tick later. That is the sPyNNaker ring-buffer timing.

Plasticity: CA3cue -> CA3cont uses the board's fixed-point STDP rule from
docs/model.md: the exponential table, the accumulating traces, the dendritic
delay of 1, A+ = A- = 6 in s16.15, and weights stored rounded down to the
synaptic weight resolution. Brian2 has no deferred updates, so the rule is
applied eagerly, with the same result. Each post spike adds its potentiation
to a working weight one tick after the spike. Each pre spike then applies
the depression, rounds the working weight down to the resolution, and
delivers the stored result. The post pathway runs before the pre pathway
within a tick, so the order of operations is the same as the deferred
update's.
"""
import argparse
import json
import math
import os
import statistics
import tempfile
import time
from dataclasses import dataclass

import numpy as np

TICK_MS = 1.0

# --------------------------------------------------------------------------
# Neuron parameter sets (docs/model.md, "Neurons"): current-based LIF with
# exponential synapses. i_offset is 0 everywhere in this network.


@dataclass(frozen=True)
class Cell:
    c_m: float
    tau_m: float
    tau_refrac: float
    tau_syn_e: float
    tau_syn_i: float
    v_rest: float
    v_reset: float
    v_thresh: float


STD = Cell(0.27, 3.0, 1.0, 0.3, 0.3, -60.0, -60.0, -57.0)
OUT = Cell(0.27, 3.0, 1.0, 0.3, 0.3, -60.0, -60.0, -57.5)
GATE = Cell(0.1, 0.1, 0.0, 0.1, 0.1, -65.0, -65.0, -64.91)

# Cell states, one-hot on the 8 content neurons.
UNEXPLORED, START, GOAL, STEP, CROSSROAD, FREE, OBSTACLE, DEAD_END = range(8)

# PPC of the navigation app: one command per direction (up, left, down, right).
PPC_COMMANDS = 4
PPC_INIT_DELAY = 7
PPC_OP_DELAY = 30
PPC_MATCH_STATES = (GOAL, STEP, CROSSROAD)

# STDP constants in the board's fixed point.
TRACE_ONE = 2048                 # trace value 1.0
S1615 = 32768.0                  # weight value 1.0 in s16.15
STDP_A = 6.0 * S1615             # A+ = A- = 6, not scaled by w_max
STDP_WMAX = 6.0 * S1615
STDP_TAU = 3.0
STDP_TABLE = [math.floor(TRACE_ONE * math.exp(-k / STDP_TAU)) for k in range(24)] + [0]


# --------------------------------------------------------------------------
# Network description: plain Python data, no Brian2, so the counts can be
# checked without a build. The LIF neurons form one index space ("lif"). The
# injector IL is a second index space ("il"), a spike generator.


@dataclass(frozen=True)
class Pop:
    name: str
    space: str   # "lif" or "il"
    start: int
    size: int

    def __getitem__(self, k):
        if not 0 <= k < self.size:
            raise IndexError(f'{self.name}[{k}]')
        return self.start + k


class Circuit:
    def __init__(self, width, height):
        self.width, self.height = width, height
        self.cells_n = width * height
        self.bits = math.ceil(math.log2(self.cells_n + 1))
        self.cells = []          # Cell of each LIF neuron
        self.il_size = 0
        self.pops = {}
        # fused static synapses: (pre space, receptor) -> list of (pre, post, w, d)
        self.static = {('lif', 'exc'): [], ('lif', 'inh'): [],
                       ('il', 'exc'): [], ('il', 'inh'): []}
        self.plastic = None      # (pre Pop, post Pop), all to all
        self.projections = []    # (name, synapse count), for the record

    def population(self, name, size, cell=None):
        """A LIF population (cell given) or a block of injector channels."""
        if cell is None:
            pop = Pop(name, 'il', self.il_size, size)
            self.il_size += size
        else:
            pop = Pop(name, 'lif', len(self.cells), size)
            self.cells.extend([cell] * size)
        self.pops[name] = pop
        return pop

    def connect(self, pre, post, pairs, weight, delay, receptor='exc'):
        """Static synapses of one weight and delay between local indices."""
        assert post.space == 'lif' and delay >= 1
        rows = self.static[(pre.space, receptor)]
        n = 0
        for i, j in pairs:
            rows.append((pre[i], post[j], float(weight), int(delay)))
            n += 1
        self.projections.append((f'{pre.name} -> {post.name} ({receptor})', n))

    def connect_plastic(self, pre, post):
        self.plastic = (pre, post)
        self.projections.append((f'{pre.name} -> {post.name} (STDP)', pre.size * post.size))

    def code_bits(self, code):
        return [b for b in range(self.bits) if code >> b & 1]

    @property
    def n_lif(self):
        return len(self.cells)

    @property
    def n_synapses(self):
        return sum(n for _, n in self.projections)

    @property
    def n_plastic(self):
        pre, post = self.plastic
        return pre.size * post.size


def input_layer(c):
    """IL: cue bits 0..B-1, content B..B+7, the PPC searching input B+8, and
    channel B+9, which starts the constant source's latch (tick 1)."""
    il = c.population('IL', c.bits + 10)
    c.il_cue = Pop('IL.cue', 'il', il.start, c.bits)
    c.il_content = Pop('IL.content', 'il', il.start + c.bits, 8)
    c.il_search = Pop('IL.search', 'il', il.start + c.bits + 8, 1)
    c.il_starter = Pop('IL.starter', 'il', il.start + c.bits + 9, 1)
    return il


def constant_source(c):
    """A latch that fires every tick after one starting spike (self loop w1 d1)."""
    latch = c.population('DG.const', 1, GATE)
    c.connect(c.il_starter, latch, [(0, 0)], 1.0, 1)
    c.connect(latch, latch, [(0, 0)], 1.0, 1)
    return latch


def dentate_gyrus(c, latch):
    """DG: binary -> one-hot decoder from IL cue bits, one AND gate per code.

    NOT gate b: driven every tick by the constant source (and its starter), and
    inhibited by IL bit b. AND gate for code p: an output neuron receives the
    literals of p (IL bit b where p has a 1, NOT b where it has a 0). An "any
    input" OR neuron sees the same literals one tick earlier and inhibits the
    output with weight B-1, so the output fires only when all B literals are
    present. Only codes 1..W*H are built (the original builds all 2^B gates and
    wires only those codes)."""
    B, n = c.bits, c.cells_n
    nots = c.population('DG.not', B, GATE)
    ors = c.population('DG.or', n, GATE)
    ands = c.population('DG.and', n, GATE)
    c.connect(c.il_starter, nots, [(0, b) for b in range(B)], 1.0, 1)
    c.connect(latch, nots, [(0, b) for b in range(B)], 1.0, 1)
    c.connect(c.il_cue, nots, [(b, b) for b in range(B)], 1.0, 1, 'inh')
    ones = [(b, p - 1) for p in range(1, n + 1) for b in range(B) if p >> b & 1]
    zeros = [(b, p - 1) for p in range(1, n + 1) for b in range(B) if not p >> b & 1]
    # Delays line the literals up: IL bits reach OR at +2 and AND at +3, NOT
    # outputs (one tick behind IL) reach OR at +1 and AND at +2.
    c.connect(c.il_cue, ors, ones, 1.0, 2)
    c.connect(c.il_cue, ands, ones, 1.0, 3)
    c.connect(nots, ors, zeros, 1.0, 1)
    c.connect(nots, ands, zeros, 1.0, 2)
    c.connect(ors, ands, [(g, g) for g in range(n)], float(B - 1), 1, 'inh')
    return ands


def ca3(c, dg_out):
    """CA3cue (one neuron per cell), CA3cont (one per state), the plastic map."""
    cue = c.population('CA3cue', c.cells_n, STD)
    cont = c.population('CA3cont', 8, OUT)
    c.connect(dg_out, cue, [(g, g) for g in range(c.cells_n)], 6.0, 1)
    c.connect(c.il_content, cont, [(k, k) for k in range(8)], 6.0, 4)
    c.connect_plastic(cue, cont)
    return cue, cont


def ca1_and_output(c, cue, cont):
    """CA1: one-hot -> binary encoder (one OR gate per bit), then OL."""
    B = c.bits
    ca1 = c.population('CA1', B, GATE)
    ol = c.population('OL', B + 8, OUT)
    c.connect(cue, ca1, [(p - 1, b) for p in range(1, c.cells_n + 1) for b in c.code_bits(p)], 1.0, 1)
    c.connect(ca1, ol, [(b, b) for b in range(B)], 6.0, 1)
    c.connect(cont, ol, [(k, B + k) for k in range(8)], 6.0, 2)
    return ol


def ppc(c, cont):
    """PPC table of docs/model.md. The command outputs are allocated first, so
    they sit right after OL in the LIF index space and one monitor covers both."""
    N = PPC_COMMANDS
    cmd = c.population('PPC.out', N, OUT)
    init = c.population('PPC.init', 1, STD)
    chain = c.population('PPC.delay', N, STD)
    match = c.population('PPC.match', N, STD)
    inh = c.population('PPC.inh', 1, STD)
    c.connect(c.il_search, init, [(0, 0)], 6.0, 1)
    c.connect(init, chain, [(0, 0)], 6.0, PPC_INIT_DELAY)
    c.connect(chain, chain, [(i, i + 1) for i in range(N - 1)], 6.0, PPC_OP_DELAY)
    c.connect(chain, match, [(i, i) for i in range(N)], 2.5, 1)
    c.connect(cont, match, [(k, i) for k in PPC_MATCH_STATES for i in range(N)], 2.5, 1)
    c.connect(match, cmd, [(i, i) for i in range(N)], 6.0, 1)
    c.connect(chain, inh, [(N - 1, 0)], 6.0, 1)
    c.connect(inh, match, [(0, i) for i in range(N)], 6.0, 1, 'inh')
    return cmd


def build_circuit(width, height):
    c = Circuit(width, height)
    input_layer(c)
    latch = constant_source(c)
    dg_out = dentate_gyrus(c, latch)
    cue, cont = ca3(c, dg_out)
    c.ol = ca1_and_output(c, cue, cont)
    c.ppc_out = ppc(c, cont)
    assert c.ppc_out.start == c.ol.start + c.ol.size
    return c


def stdp_shift(c):
    """sPyNNaker's weight shift for CA3cont: ceil(log2 of its largest possible
    input, 6 + 6*W*H), capped at 15 as hipponav does (unit resolution)."""
    return min(15, math.ceil(math.log2(6.0 + 6.0 * c.cells_n)))


# --------------------------------------------------------------------------
# Open-loop host: the memory operations a navigation run issues (docs/model.md,
# "Operations"), written into an injection table up front. The random choices
# use numpy's default_rng(seed) with the same draws, in the same order, as the
# reference kit's baseline, so both scripts issue the same operations.


class OpenLoopHost:
    def __init__(self, c, seed):
        self.c = c
        self.rng = np.random.default_rng(seed)
        self.table = {}      # tick -> set of IL channels
        self.stored = {}     # position -> state learned last
        self.checks = []     # (recall tick, position, expected state)

    def inject(self, tick, channels):
        self.table.setdefault(tick, set()).update(channels)

    def cue(self, p):
        return [self.c.il_cue[b] for b in self.c.code_bits(p)]

    def learn(self, t, p, state):
        """Reinforced learn: 3 ticks of cue + content, the reinforcing recall
        at +30, the next operation at +60."""
        for k in range(3):
            self.inject(t + k, self.cue(p) + [self.c.il_content[state]])
        self.stored[p] = state
        self.recall(t + 30, p)
        return t + 60

    def recall(self, t, p):
        self.inject(t, self.cue(p))
        self.checks.append((t, p, self.stored.get(p)))

    def spike_arrays(self):
        chans, ticks = [], []
        for t in sorted(self.table):
            for ch in sorted(self.table[t]):
                chans.append(ch)
                ticks.append(t)
        return np.array(chans, dtype=np.int64), np.array(ticks, dtype=np.int64)


def navigate(c, total_ticks, seed=1):
    """Sense / recall-window / pick-and-move iterations until the end of the run."""
    W, H = c.width, c.height
    host = OpenLoopHost(c, seed)

    def pos(cell):
        return cell[1] * W + cell[0] + 1

    host.inject(1, [c.il_starter[0]])           # start the constant source
    start, goal = (min(2, W - 1), 0), (W - 1, H - 1)
    t = host.learn(10, pos(start), START)
    t = host.learn(t, pos(goal), GOAL)
    here, heading = start, 2                     # facing down
    steps = ((0, -1), (-1, 0), (0, 1), (1, 0))   # up, left, down, right
    # worst-case iteration: 3 sensing learns, 15 + 123 ticks, 2 learns
    longest = 3 * 60 + 15 + 123 + 2 * 60
    while t + longest <= total_ticks - 20:
        around = {}
        for d, (dx, dy) in enumerate(steps):
            x, y = here[0] + dx, here[1] + dy
            if 0 <= x < W and 0 <= y < H and (d + 2) % 4 != heading:
                around[d] = (x, y)
        # sense: learn what a sensor would report (a quarter are obstacles)
        for d, q in around.items():
            if q != goal:
                t = host.learn(t, pos(q), OBSTACLE if host.rng.random() < 0.25 else FREE)
        t += 15
        # recall window: searching spike, then one 30-tick slot per direction
        host.inject(t, [c.il_search[0]])
        for d in range(4):
            if d in around:
                host.recall(t + 3 + 30 * d, pos(around[d]))
        t += 3 + 120
        # pick a passable neighbour at random and move, else mark a dead end
        open_dirs = [d for d, q in around.items() if host.stored.get(pos(q)) in (FREE, STEP, GOAL)]
        if open_dirs:
            d = open_dirs[int(host.rng.integers(len(open_dirs)))]
            t = host.learn(t, pos(around[d]), STEP)
            if len(open_dirs) > 1:
                t = host.learn(t, pos(here), CROSSROAD)
            here, heading = around[d], d
        else:
            t = host.learn(t, pos(here), DEAD_END)
            heading = (heading + 2) % 4
    return host


def score_recalls(c, out_idx, out_ticks, checks):
    """A recall of p at tick T is right when OL shows exactly the cue bits of p
    at T+6 and exactly the stored content neuron at T+7."""
    B = c.bits
    fired = {}
    for i, t in zip(out_idx, out_ticks):
        fired.setdefault(int(t), set()).add(int(i))   # index within the OL+PPC.out block
    ok = total = 0
    misses = []
    for T, p, state in checks:
        if state is None:
            continue
        total += 1
        bits = {i for i in fired.get(T + 6, ()) if i < B}
        content = {i - B for i in fired.get(T + 7, ()) if B <= i < B + 8}
        if bits == set(c.code_bits(p)) and content == {state}:
            ok += 1
        else:
            misses.append((T, p, state, sorted(bits), sorted(content)))
    return ok, total, misses


# --------------------------------------------------------------------------
# Brian2 model

LIF_MODEL = '''
v : 1
i_exc : 1
i_inh : 1
refr : integer
r_m : 1 (constant)
m_gain : 1 (constant)
e_decay : 1 (constant)
i_decay : 1 (constant)
e_scale : 1 (constant)
i_scale : 1 (constant)
v_rest : 1 (constant)
v_reset : 1 (constant)
v_th : 1 (constant)
t_ref : integer (constant)
'''
# One tick: v moves towards the drive by (1 - e^-dt/tau_m) of the gap unless
# refractory, then both synaptic currents decay.
LIF_TICK = '''
hold = int(refr > 0)
v = v + (1 - hold) * m_gain * ((i_exc - i_inh) * r_m + v_rest - v)
refr = refr - hold
i_exc = i_exc * e_decay
i_inh = i_inh * i_decay
'''

# Per synapse: w is the stored weight, the one a spike delivers. wq is the
# working weight in s16.15 units. pre_tr / post_tr are the fixed-point traces
# right after the latest pre spike / post spike, stamped pre_at / post_at. A
# post spike is stamped with the tick the rule sees it (spike + 1). The
# all-to-all wiring keeps every synapse's copy of a neuron's trace identical.
STDP_MODEL = '''
w : 1
wq : 1
pre_tr : 1
post_tr : 1
pre_at : integer
post_at : integer
'''
STDP_ON_POST = '''
wq = clip(wq + floor(a_q * floor(pre_tr * stdp_table((t_in_timesteps - pre_at) * tick) / 2048) / 2048), 0, wmax_q)
post_tr = floor(post_tr * stdp_table((t_in_timesteps - post_at) * tick) / 2048) + 2048
post_at = t_in_timesteps
'''
STDP_ON_PRE = '''
wq = clip(wq - floor(a_q * floor(post_tr * stdp_table((t_in_timesteps - post_at) * tick) / 2048) / 2048), 0, wmax_q)
wq = floor(wq / res_q) * res_q
w = wq / 32768
i_exc_post += w * e_scale_post
pre_tr = floor(pre_tr * stdp_table((t_in_timesteps - pre_at) * tick) / 2048) + 2048
pre_at = t_in_timesteps
'''


def configure_target(target, threads):
    from brian2 import prefs, set_device
    if target == 'cpp_standalone':
        set_device('cpp_standalone', build_on_run=False)
        if threads > 1:
            prefs.devices.cpp_standalone.openmp_threads = threads
    else:
        prefs.codegen.target = target


def to_brian2(c, chans, ticks, count_spikes):
    from brian2 import (NeuronGroup, Synapses, SpikeGeneratorGroup, SpikeMonitor,
                        TimedArray, Network, defaultclock, ms)
    dt = TICK_MS
    defaultclock.dt = dt * ms
    cells = c.cells

    def per_cell(f):
        return np.array([f(x) for x in cells], dtype=float)

    lif = NeuronGroup(c.n_lif, LIF_MODEL, threshold='v >= v_th',
                      reset='v = v_reset; refr = t_ref', method=None, name='lif')
    lif.run_regularly(LIF_TICK, when='groups', name='lif_tick')
    lif.r_m = per_cell(lambda x: x.tau_m / x.c_m)
    lif.m_gain = per_cell(lambda x: 1.0 - math.exp(-dt / x.tau_m))
    lif.e_decay = per_cell(lambda x: math.exp(-dt / x.tau_syn_e))
    lif.i_decay = per_cell(lambda x: math.exp(-dt / x.tau_syn_i))
    lif.e_scale = per_cell(lambda x: x.tau_syn_e / dt * (1.0 - math.exp(-dt / x.tau_syn_e)))
    lif.i_scale = per_cell(lambda x: x.tau_syn_i / dt * (1.0 - math.exp(-dt / x.tau_syn_i)))
    lif.v_rest = per_cell(lambda x: x.v_rest)
    lif.v_reset = per_cell(lambda x: x.v_reset)
    lif.v_th = per_cell(lambda x: x.v_thresh)
    lif.t_ref = np.array([math.ceil(x.tau_refrac / dt) for x in cells], dtype=np.int32)
    lif.v = per_cell(lambda x: x.v_rest)

    il = SpikeGeneratorGroup(c.il_size, chans, ticks * dt * ms, name='il')

    # Static synapses are fused into one Synapses object per (pre space,
    # receptor), so Brian2's per-object, per-tick cost stays low.
    objects = [lif, il]
    for (space, receptor), rows in c.static.items():
        if not rows:
            continue
        a = np.array(rows)
        cur = 'i_exc' if receptor == 'exc' else 'i_inh'
        scale = 'e_scale' if receptor == 'exc' else 'i_scale'
        s = Synapses(il if space == 'il' else lif, lif, 'w : 1 (constant)',
                     on_pre=f'{cur}_post += w * {scale}_post', name=f'static_{space}_{receptor}')
        s.connect(i=a[:, 0].astype(np.int64), j=a[:, 1].astype(np.int64))
        s.w = a[:, 2]
        s.delay = (a[:, 3] - 1) * dt * ms
        objects.append(s)

    pre, post = c.plastic
    shift = stdp_shift(c)
    plastic = Synapses(lif[pre.start:pre.start + pre.size], lif[post.start:post.start + post.size],
                       STDP_MODEL, on_pre=STDP_ON_PRE, on_post=STDP_ON_POST,
                       delay={'pre': 0 * ms, 'post': dt * ms},
                       namespace=dict(stdp_table=TimedArray(np.array(STDP_TABLE, dtype=float), dt=dt * ms),
                                      tick=dt * ms, a_q=STDP_A, wmax_q=STDP_WMAX,
                                      res_q=float(2 ** shift)),
                       name='ca3_stdp')
    plastic.connect()                 # all to all
    plastic.pre_at = -10 ** 6         # "no spike yet": far beyond the table
    plastic.post_at = -10 ** 6
    plastic.post.order = plastic.pre.order - 1   # potentiation before depression in a tick
    objects.append(plastic)

    out = SpikeMonitor(lif[c.ol.start:c.ppc_out.start + c.ppc_out.size], name='out_mon')
    objects.append(out)
    counter = None
    if count_spikes:
        counter = SpikeMonitor(lif, record=False, name='all_mon')
        objects.append(counter)
    return Network(*objects), out, plastic, counter


# --------------------------------------------------------------------------


def main():
    ap = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    ap.add_argument('--grid', type=int, default=6, help='N for an N x N grid')
    ap.add_argument('--ms', type=int, default=20000, help='simulated ticks (1 ms each)')
    ap.add_argument('--repeats', type=int, default=3)
    ap.add_argument('--target', default='cpp_standalone', choices=['cpp_standalone', 'cython', 'numpy'])
    ap.add_argument('--threads', type=int, default=1, help='OpenMP threads (cpp_standalone)')
    ap.add_argument('--chunk', type=int, default=0,
                    help='cython/numpy only: one run() per CHUNK ms, like a host in the loop')
    ap.add_argument('--seed', type=int, default=1, help='schedule RNG seed')
    ap.add_argument('--count-spikes', action='store_true', help='also count all LIF spikes (one more monitor)')
    ap.add_argument('--outdir', default=os.path.join(tempfile.gettempdir(), 'hipponav-brian2'),
                    help='cpp_standalone project directory root')
    ap.add_argument('--json', default=None, help='append one JSON line with the results')
    ap.add_argument('--verbose', action='store_true', help='list wrong recalls')
    a = ap.parse_args()
    if a.repeats < 1:
        ap.error('--repeats must be >= 1')

    t_build = time.perf_counter()
    c = build_circuit(a.grid, a.grid)
    host = navigate(c, a.ms, a.seed)
    chans, ticks = host.spike_arrays()
    configure_target(a.target, a.threads)
    from brian2 import ms, device
    net, out, plastic, counter = to_brian2(c, chans, ticks, a.count_spikes)

    res = dict(grid=a.grid, target=a.target, threads=a.threads, sim_ms=a.ms, chunk=a.chunk,
               seed=a.seed, neurons=c.n_lif + c.il_size, neurons_lif=c.n_lif, il_sources=c.il_size,
               synapses=c.n_synapses, syn_static=c.n_synapses - c.n_plastic, syn_stdp=c.n_plastic,
               B=c.bits, il_spikes=int(len(chans)), recalls=len(host.checks),
               stdp_resolution=2.0 ** (stdp_shift(c) - 15))
    print(f'# {a.grid}x{a.grid} grid, B={c.bits}: {c.n_lif} LIF neurons + {c.il_size} IL sources, '
          f'{c.n_synapses} synapses ({c.n_plastic} STDP); {len(chans)} IL spikes, '
          f'{len(host.checks)} recalls; target {a.target}, {a.threads} thread(s)', flush=True)

    walls, inner = [], []
    if a.target == 'cpp_standalone':
        net.run(a.ms * ms)            # records the run; nothing is simulated yet
        res['build_python_s'] = time.perf_counter() - t_build
        project = os.path.join(a.outdir, f'grid{a.grid}-threads{a.threads}')
        t0 = time.perf_counter()
        device.build(directory=project, compile=True, run=False, with_output=False)
        res['codegen_compile_s'] = time.perf_counter() - t0
        print(f'python build {res["build_python_s"]:.2f} s, codegen + compile '
              f'{res["codegen_compile_s"]:.2f} s ({project})', flush=True)
        for r in range(a.repeats):
            t0 = time.perf_counter()
            device.run(directory=project, with_output=False)
            walls.append(time.perf_counter() - t0)
            inner.append(float(device._last_run_time))
            print(f'  run {r + 1}/{a.repeats}: {walls[-1]:.3f} s wall (binary), '
                  f'{inner[-1]:.3f} s Brian2 main loop', flush=True)
    else:
        res['build_python_s'] = time.perf_counter() - t_build
        t0 = time.perf_counter()
        net.run(0 * ms)               # code generation (and compilation for cython)
        net.store('start')
        res['codegen_compile_s'] = time.perf_counter() - t0
        print(f'python build {res["build_python_s"]:.2f} s, codegen / compile via run(0) '
              f'{res["codegen_compile_s"]:.2f} s', flush=True)
        for r in range(a.repeats):
            net.restore('start')
            t0 = time.perf_counter()
            done = 0
            step = a.chunk if a.chunk > 0 else a.ms
            while done < a.ms:
                n = min(step, a.ms - done)
                net.run(n * ms)
                done += n
            walls.append(time.perf_counter() - t0)
            print(f'  run {r + 1}/{a.repeats}: {walls[-1]:.3f} s wall', flush=True)

    out_idx = np.asarray(out.i[:])
    out_ticks = np.rint(np.asarray(out.t[:] / ms)).astype(np.int64)
    ok, total, misses = score_recalls(c, out_idx, out_ticks, host.checks)
    w = np.asarray(plastic.w[:])
    res.update(wall_s=walls, wall_min=min(walls), wall_median=statistics.median(walls),
               ticks_per_s_best=a.ms / min(walls), ticks_per_s_median=a.ms / statistics.median(walls),
               recall_ok=ok, recall_total=total, out_spikes=int(len(out_idx)),
               w_ge3=int((w >= 3).sum()))
    if inner:
        # Brian2's own main-loop time: no process start, file I/O or in-binary
        # synapse creation (all of which wall_s includes)
        res.update(inner_s=inner, inner_min=min(inner), inner_median=statistics.median(inner),
                   ticks_per_s_inner_best=a.ms / min(inner),
                   ticks_per_s_inner_median=a.ms / statistics.median(inner))
    if counter is not None:
        res['lif_spikes'] = int(counter.num_spikes)
    if a.verbose:
        for T, p, state, bits, content in misses:
            print(f'    wrong recall at {T}: p={p} want bits {c.code_bits(p)} state {state}, '
                  f'got bits {bits} states {content}')
    print(f'wall best {res["wall_min"]:.3f} s, median {res["wall_median"]:.3f} s = '
          f'{res["ticks_per_s_best"]:.0f} / {res["ticks_per_s_median"]:.0f} ticks/s; '
          f'recalls right {ok}/{total}; OL + PPC output spikes {len(out_idx)}; '
          f'STDP weights >= 3: {res["w_ge3"]}'
          + (f'; LIF spikes {res["lif_spikes"]}' if 'lif_spikes' in res else ''), flush=True)
    if a.json:
        with open(a.json, 'a') as f:
            f.write(json.dumps(res) + '\n')


if __name__ == '__main__':
    main()
