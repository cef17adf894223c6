"""Would ``torch.compile`` (inductor, CPU) make the Python learner step fast?

    python benchmarks/compile_probe.py [--runs 1 240] [--execs 3] [--repeats 5] [--variants ...]

Measures, for :class:`tsc.learner.ForwardAccumulationLearner` (LSTM, hidden size 5,
4 control states, 3 actions, history gradients, lookahead 0) driven with random
inputs as ``tests/test_learner.py::_drive`` does, over executions of 19 steps
(``learner.begin(1)`` before each):

1. eager: microseconds per step (``forward`` + ``learn``) and run-steps/s at each R
   (runs = len(seeds)), after a warm-up; the native ``FusedLearner`` beside it for
   reference;
2. ``torch.compile`` of the step, each variant in two fresh subprocesses sharing one
   empty ``TORCHINDUCTOR_CACHE_DIR`` (the first start compiles cold, the second finds
   inductor's on-disk caches warm):

   - ``method-default`` / ``method-dynamic``: ``torch.compile(learner.forward)`` and
     ``torch.compile(learner.learn)`` with the default ``dynamic`` and ``dynamic=True``;
   - ``pure-default`` / ``pure-dynamic``: a pure function written here (:func:`pure_step`,
     checked against the learner) that does one whole step, its growing state
     (sensitivities, trace) passed in and returned, run over whole executions;
   - ``pure-static-t9``: the same function with ``dynamic=False`` at one fixed step
     index (t = 9, state frozen, the same call repeated): the best case of a static
     graph, against the same function run eagerly at the same state.

   For each: wall seconds until the first compiled step returns (and until the first
   execution ends), the graphs compiled over the first execution, at which steps and
   why (dynamo's recompile log: recompilations as t grows), graph breaks, whether
   dynamo's recompile limit was hit, the largest parameter difference from the eager
   learner after the warm-up executions, and the steady-state time per step against
   the eager learner timed alternately in the same process;
3. the per-call floor: a trivial compiled function (``x + 1`` on 5 elements) against
   the same call eager.

Timings are per step over ``--execs`` executions, repeated ``--repeats`` times; the
tables give the best and the median of the repeats. One torch thread (``--threads``).
The whole script takes several minutes on a 2-core machine, most of it compiling.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

STEPS = 19
STATES = 4
ACTIONS = 3
FIXED_T = 9
VARIANTS = ("method-default", "method-dynamic", "pure-default", "pure-dynamic", "pure-static-t9")


# -- inputs and eager driving ---------------------------------------------------------
def make_inputs(runs: int, executions: int, seed: int = 0) -> list[list[tuple]]:
    """Per execution, per step: (state, last, fail, mask, init, chosen, step_failure, active, u)."""
    import torch

    gen = torch.Generator().manual_seed(seed)
    active = torch.ones(runs, dtype=torch.bool)
    out = []
    for _ in range(executions):
        state = torch.zeros(runs, dtype=torch.long)
        last = torch.zeros(runs, dtype=torch.long)
        fail = torch.zeros(runs, dtype=torch.bool)
        init = torch.ones(runs, dtype=torch.bool)
        steps = []
        for _ in range(STEPS):
            mask = torch.rand(runs, ACTIONS, generator=gen) < 0.7
            mask[:, 0] = True
            chosen = torch.randint(0, ACTIONS, (runs,), generator=gen)
            f = torch.rand(runs, generator=gen) < 0.5
            u = torch.rand(runs, generator=gen).clamp(min=1e-6)
            steps.append((state, last, fail, mask, init, chosen, f, active, u))
            state = torch.randint(0, STATES, (runs,), generator=gen)
            last, fail, init = chosen, f, torch.zeros(runs, dtype=torch.bool)
        out.append(steps)
    return out


def learner_step(learner, inp) -> None:
    state, last, fail, mask, init, chosen, f, active, _ = inp
    learner(state, last, fail, mask, init)
    learner.learn(chosen, mask, f, active)


def run_executions(step, begin, inputs, count: int, offset: int = 0) -> float:
    """Seconds for ``count`` executions (cycling through ``inputs``)."""
    start = time.perf_counter()
    for e in range(count):
        begin()
        for inp in inputs[(offset + e) % len(inputs)]:
            step(inp)
    return time.perf_counter() - start


def best_median(samples: list[float]) -> tuple[float, float]:
    return min(samples), statistics.median(samples)


def new_learner(runs: int, fused: bool = False):
    from tsc.learner import ForwardAccumulationLearner

    if fused:
        from tsc import fused as fused_mod

        if not fused_mod.available():
            return None
        return fused_mod.FusedLearner(STATES, ACTIONS, list(range(runs)))
    return ForwardAccumulationLearner(STATES, ACTIONS, list(range(runs)))


def eager_baseline(runs: int, execs: int, repeats: int, fused: bool = False) -> list[float] | None:
    """Seconds per step, one sample per repeat, after two warm-up executions."""
    learner = new_learner(runs, fused)
    if learner is None:
        return None
    inputs = make_inputs(runs, 4)
    step, begin = (lambda inp: learner_step(learner, inp)), (lambda: learner.begin(1))
    run_executions(step, begin, inputs, 2)
    return [run_executions(step, begin, inputs, execs, r) / (execs * STEPS) for r in range(repeats)]


# -- a pure step function -----------------------------------------------------------
def pure_step(w_input, w_hidden, bias, w_out, b_out, h_prev, c_prev, sens, tr_index, tr_sign, tr_h,
              control_state, last_action, failure, mask, is_init, u, chosen, step_failure, active):
    """One step of ForwardAccumulationLearner (history, lookahead 0, probs loss, default
    lr/clip/forget bias): forward, action sample from ``u``, sensitivity update, SGD.
    All state in, all state out; shapes depend only on R and on t (via sens/trace)."""
    import torch

    from tsc.learner import _row_sum_norm2, loss_weights

    runs, copies, hs = h_prev.shape
    n_act = w_out.shape[1]
    index = (last_action * STATES + control_state).view(runs, copies)
    sign = torch.where(failure, -1.0, 1.0).masked_fill(is_init, 0.0).view(runs, copies)
    w_in = w_input.gather(1, index.unsqueeze(-1).expand(-1, -1, w_input.shape[-1]))
    z = sign.unsqueeze(-1) * w_in + torch.bmm(h_prev, w_hidden.transpose(1, 2)) + bias.unsqueeze(1)
    zi, zf, zo, zg = z.chunk(4, dim=-1)
    i, f, o, g = torch.sigmoid(zi), torch.sigmoid(zf + 1.0), torch.sigmoid(zo), torch.tanh(zg)
    c = f * c_prev + i * g
    tc = torch.tanh(c)
    h = o * tc
    logits = torch.bmm(h, w_out.transpose(1, 2)) + b_out.unsqueeze(1)
    output = torch.softmax(logits, dim=-1)
    # act
    flat = output.reshape(-1, n_act)
    masked = flat * mask.reshape(-1, n_act)
    probs = masked / masked.sum(-1, keepdim=True)
    cdf = probs.cumsum(-1)
    action = (cdf < u.unsqueeze(-1) * cdf[..., -1:]).sum(-1).clamp(max=n_act - 1)
    # forward sensitivities
    k = o * (1 - tc * tc)
    dc = torch.stack([g * i * (1 - i), c_prev * f * (1 - f), torch.zeros_like(o), i * (1 - g * g)], dim=-2)
    dh = k.unsqueeze(-2) * dc
    dh[..., 2, :] = tc * o * (1 - o)
    eye = torch.eye(hs)
    direct = torch.cat([dh, dc], dim=-1)
    direct = (direct.unsqueeze(-1) * torch.cat([eye, eye], dim=0).unsqueeze(0)).permute(0, 1, 3, 2, 4).reshape(
        runs, copies * 2 * hs, 4 * hs)
    n = runs * copies
    jac_h = torch.bmm(direct, w_hidden).view(n, 2 * hs, hs)
    jac_c = torch.cat([torch.diag_embed(k * f), torch.diag_embed(f)], dim=-2).view(n, 2 * hs, hs)
    jac = torch.cat([jac_h, jac_c], dim=-1)
    sens = torch.cat([torch.bmm(jac, sens), direct.view(n, 2 * hs, 4 * hs)], dim=-1)
    tr_index = torch.cat([tr_index, index.unsqueeze(2)], dim=2)
    tr_sign = torch.cat([tr_sign, sign.unsqueeze(2)], dim=2)
    tr_h = torch.cat([tr_h, h_prev.unsqueeze(2)], dim=2)
    # SGD step
    weights = loss_weights(chosen, mask, step_failure.float(), 1).view(runs, copies, n_act)
    weights = weights * active.float().view(-1, 1, 1)
    total = weights.sum(-1, keepdim=True)
    g_p = -weights + total * torch.softmax(output, dim=-1)
    g_y = output * (g_p - (g_p * output).sum(-1, keepdim=True))
    g_h = torch.bmm(g_y, w_out)
    delta = torch.bmm(g_h.view(-1, 1, hs), sens[:, :hs, :]).view(runs, copies, -1, 4 * hs)
    rows = tr_index.flatten(1)
    row_grad = (delta * tr_sign.unsqueeze(-1)).flatten(1, 2)
    input_norm2 = _row_sum_norm2(rows, row_grad)
    g_wh = torch.bmm(delta.flatten(1, 2).transpose(1, 2), tr_h.flatten(1, 2))
    g_b = delta.sum((1, 2))
    g_wo = torch.bmm(g_y.transpose(1, 2), h)
    g_bo = g_y.sum(1)
    norm = torch.sqrt(input_norm2 + sum(x.pow(2).flatten(1).sum(1) for x in (g_wh, g_b, g_wo, g_bo)))
    scale = torch.clamp(5.0 / (norm + 1e-12), max=1.0) * 0.1
    w_hidden = w_hidden - scale.view(-1, 1, 1) * g_wh
    bias = bias - scale.view(-1, 1) * g_b
    w_out = w_out - scale.view(-1, 1, 1) * g_wo
    b_out = b_out - scale.view(-1, 1) * g_bo
    run = torch.arange(runs).unsqueeze(1).expand_as(rows)
    w_input = w_input.index_put((run, rows), -scale.view(-1, 1, 1) * row_grad, accumulate=True)
    return w_input, w_hidden, bias, w_out, b_out, h, c, sens, tr_index, tr_sign, tr_h, probs, output, action


class PureDriver:
    """Keeps the learner's state as tensors and steps it with ``fn`` (pure_step, compiled or not)."""

    NAMES = ("w_input", "w_hidden", "bias", "w_out", "b_out")

    def __init__(self, runs: int, fn):
        import torch

        from tsc.learner import init_params

        self.runs, self.fn = runs, fn
        params = init_params([STATES * ACTIONS] * runs, ACTIONS, 5, list(range(runs)))
        self.params = [params[k].clone() for k in self.NAMES]
        self.torch = torch

    def begin(self) -> None:
        t, r = self.torch, self.runs
        self.state = [t.zeros(r, 1, 5), t.zeros(r, 1, 5), t.zeros(r, 10, 0), t.zeros(r, 1, 0, dtype=t.long),
                      t.zeros(r, 1, 0), t.zeros(r, 1, 0, 5)]

    def inputs(self, inp) -> tuple:
        state, last, fail, mask, init, chosen, f, active, u = inp
        return (*self.params, *self.state, state, last, fail, mask, init, u, chosen, f, active)

    def step(self, inp) -> None:
        out = self.fn(*self.inputs(inp))
        self.params, self.state = list(out[:5]), list(out[5:11])


# -- the compiled variants (run in a child process) ---------------------------------
def dynamo_counts() -> dict:
    from torch._dynamo.utils import counters

    limit = sum(v for k, v in counters["unimplemented"].items() if "recompile limit" in k.lower()) + sum(
        v for k, v in counters["graph_break"].items() if "recompile limit" in k.lower())
    return {"graphs": counters["stats"]["unique_graphs"], "frames": counters["frames"]["total"],
            "breaks": sum(v for k, v in counters["graph_break"].items() if "recompile limit" not in k.lower()),
            "limit": limit}


class RecompileReasons:
    """Collects dynamo's recompile log records (``TORCH_LOGS=recompiles``): per function,
    the first guard that failed (``== <int>`` as ``== N``), with counts."""

    def __init__(self):
        import logging

        import torch._logging

        torch._logging.set_logs(recompiles=True)
        self.seen: dict[str, int] = {}
        probe = self

        class Handler(logging.Handler):
            def emit(self, record):
                probe.add(record.getMessage())

        self.handler = Handler()
        logging.getLogger("torch._dynamo.guards.__recompiles").addHandler(self.handler)

    def add(self, text: str) -> None:
        lines = [ln.strip() for ln in text.splitlines()]
        func = next((ln.split()[2] for ln in lines if ln.startswith("Recompiling function")), "?")
        reason = next((ln for ln in lines if re.match(r"- \d+/\d+: ", ln)), "- ?: ?")
        reason = re.sub(r"== \d+", "== N", reason.split(": ", 1)[1].split("#")[0].strip())[:90]
        key = f"{func}: {reason}"
        self.seen[key] = self.seen.get(key, 0) + 1

    def clear(self) -> None:
        self.seen = {}

    def summary(self) -> str:
        return "; ".join(f"{k} (x{v})" for k, v in self.seen.items()) or "none"


def short_error(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return f"{type(err).__name__}: {text[0][:160] if text else ''}"


def measure_variant(variant: str, runs: int, execs: int, repeats: int, reasons: RecompileReasons,
                    stage: dict) -> dict:
    import torch
    import torch._dynamo
    from torch._dynamo.utils import counters

    torch._dynamo.reset()
    counters.clear()
    reasons.clear()
    stage["at"] = "setup"
    inputs = make_inputs(runs, 4)
    eager = new_learner(runs)
    eager_step, eager_begin = (lambda inp: learner_step(eager, inp)), (lambda: eager.begin(1))
    res: dict = {"variant": variant, "runs": runs}
    steps_compiled: dict[str, list[int]] = {}

    def compiled_during(name: str, t: int, call) -> None:
        stage["at"] = f"{name} at step t={t}"
        before = dynamo_counts()["graphs"]
        call()
        if dynamo_counts()["graphs"] > before:
            steps_compiled.setdefault(name, []).append(t)

    def tracked(step, inp, t) -> None:
        if variant.startswith("method"):
            state, last, fail, mask, init, chosen, f, active, _ = inp
            compiled_during("forward", t, lambda: learner(state, last, fail, mask, init))
            compiled_during("learn", t, lambda: learner.learn(chosen, mask, f, active))
        else:
            compiled_during("pure_step", t, lambda: step(inp))

    if variant.startswith("method"):
        learner = new_learner(runs)
        kw = {"dynamic": True} if variant == "method-dynamic" else {}
        learner.forward = torch.compile(learner.forward, **kw)
        learner.learn = torch.compile(learner.learn, **kw)
        step, begin = (lambda inp: learner_step(learner, inp)), (lambda: learner.begin(1))
        params = lambda: [learner.params[k] for k in PureDriver.NAMES]  # noqa: E731
    else:
        kw = {"dynamic": True} if variant == "pure-dynamic" else {}
        if variant == "pure-static-t9":
            kw = {"dynamic": False}
        driver = PureDriver(runs, torch.compile(pure_step, **kw))
        step, begin, params = driver.step, driver.begin, (lambda: driver.params)

    if variant == "pure-static-t9":
        # freeze the state after FIXED_T eager steps, then call the same step again and again
        ref = PureDriver(runs, pure_step)
        ref.begin()
        for inp in inputs[0][:FIXED_T]:
            ref.step(inp)
        driver.params, driver.state = [p.clone() for p in ref.params], [s.clone() for s in ref.state]
        args = driver.inputs(inputs[0][FIXED_T])
        start = time.perf_counter()
        stage["at"] = f"pure_step at step t={FIXED_T}"
        out = driver.fn(*args)
        res["first_step_s"] = time.perf_counter() - start
        want = pure_step(*args)
        res["max_abs_diff"] = max(float((a.float() - b.float()).abs().max()) for a, b in zip(out[:5], want[:5]))
        calls = execs * STEPS
        for _ in range(calls):  # warm-up
            driver.fn(*args)
        res["graphs_first_exec"] = dynamo_counts()["graphs"]
        res["steps_compiled"] = "t=9 only"
        comp, eag = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            for _ in range(calls):
                pure_step(*args)
            eag.append((time.perf_counter() - start) / calls)
            start = time.perf_counter()
            for _ in range(calls):
                driver.fn(*args)
            comp.append((time.perf_counter() - start) / calls)
        res.update(compiled=comp, eager=eag, eager_label="pure_step eager, same t", **dynamo_counts())
        res["graphs_later"] = 0
        return res

    # first execution: compile time of step 0, compiles per step
    begin()
    eager_begin()
    start = time.perf_counter()
    tracked(step, inputs[0][0], 0)
    res["first_step_s"] = time.perf_counter() - start
    eager_step(inputs[0][0])
    for t, inp in enumerate(inputs[0][1:], start=1):
        tracked(step, inp, t)
        eager_step(inp)
    res["first_exec_s"] = time.perf_counter() - start
    res["graphs_first_exec"] = dynamo_counts()["graphs"]
    res["steps_compiled"] = "; ".join(f"{k} t={','.join(map(str, v))}" for k, v in steps_compiled.items()) or "-"
    # second execution (warm-up), then check the parameters against the eager learner
    stage["at"] = "the second execution"
    begin()
    eager_begin()
    for inp in inputs[1]:
        step(inp)
        eager_step(inp)
    res["max_abs_diff"] = max(float((a - eager.params[k]).abs().max()) for a, k in zip(params(), PureDriver.NAMES))
    stage["at"] = "the timed executions"
    comp, eag = [], []
    for r in range(repeats):
        eag.append(run_executions(eager_step, eager_begin, inputs, execs, r) / (execs * STEPS))
        comp.append(run_executions(step, begin, inputs, execs, r) / (execs * STEPS))
    counts = dynamo_counts()
    res.update(compiled=comp, eager=eag, eager_label="learner eager", **counts)
    res["graphs_later"] = counts["graphs"] - res["graphs_first_exec"]
    res["reasons"] = reasons.summary()
    return res


def child_main(args) -> None:
    import torch

    torch.set_num_threads(args.threads)
    reasons = RecompileReasons()
    results = []
    for runs in args.runs:
        stage: dict = {}
        try:
            results.append(measure_variant(args.child, runs, args.execs, args.repeats, reasons, stage))
        except Exception as err:  # noqa: BLE001 - report, don't crash
            results.append({"variant": args.child, "runs": runs,
                            "error": f"{short_error(err)} (in {stage.get('at', '?')})"})
    print("JSON " + json.dumps(results))


def spawn_child(variant: str, cache_dir: str, args) -> list[dict]:
    env = dict(os.environ, TORCHINDUCTOR_CACHE_DIR=cache_dir)
    cmd = [sys.executable, os.path.abspath(__file__), "--child", variant, "--runs", *map(str, args.runs),
           "--execs", str(args.execs), "--repeats", str(args.repeats), "--threads", str(args.threads)]
    start = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=args.child_timeout)
    except subprocess.TimeoutExpired:
        return [{"variant": variant, "runs": r, "error": f"child timed out after {args.child_timeout} s"}
                for r in args.runs]
    wall = time.perf_counter() - start
    for line in proc.stdout.splitlines():
        if line.startswith("JSON "):
            out = json.loads(line[5:])
            for row in out:
                row["process_s"] = wall
            return out
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return [{"variant": variant, "runs": r, "error": f"child exited {proc.returncode}: {tail[:160]}"}
            for r in args.runs]


# -- the per-call floor ----------------------------------------------------------------
def call_floor(calls: int, repeats: int) -> dict:
    import torch

    x = torch.zeros(5)

    def plus_one(v):
        return v + 1

    compiled = torch.compile(plus_one)
    start = time.perf_counter()
    compiled(x)
    first = time.perf_counter() - start

    def loop(fn) -> float:
        start = time.perf_counter()
        for _ in range(calls):
            fn(x)
        return (time.perf_counter() - start) / calls

    eager, comp = [], []
    loop(plus_one), loop(compiled)
    for _ in range(repeats):
        eager.append(loop(plus_one))
        comp.append(loop(compiled))
    return {"first_s": first, "eager": eager, "compiled": comp}


# -- the report -----------------------------------------------------------------------
def us(samples: list[float]) -> str:
    b, m = best_median(samples)
    return f"{b * 1e6:>9,.1f} {m * 1e6:>9,.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, nargs="+", default=[1, 240], help="R values (runs = len(seeds))")
    parser.add_argument("--execs", type=int, default=3, help="executions of 19 steps per timing sample")
    parser.add_argument("--repeats", type=int, default=5, help="timing samples (best and median reported)")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--calls", type=int, default=5000, help="calls per sample of the per-call floor")
    parser.add_argument("--child-timeout", type=int, default=300, help="seconds per child process")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        return child_main(args)

    scratch = tempfile.mkdtemp(prefix="compile_probe_")
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = os.path.join(scratch, "parent")  # keep our compiles out of ~/ and /tmp
    import torch

    torch.set_num_threads(args.threads)
    from torch._functorch import config as functorch_config
    from torch._inductor import config as inductor_config

    print(f"torch {torch.__version__}, {torch.get_num_threads()} torch thread(s), {os.cpu_count()} cores; "
          f"execution = {STEPS} steps, {STATES} states, {ACTIONS} actions, hidden 5; "
          f"{args.repeats} samples x {args.execs} executions")
    print(f"inductor fx_graph_cache={inductor_config.fx_graph_cache}, "
          f"autograd cache={functorch_config.enable_autograd_cache}, "
          f"recompile_limit={torch._dynamo.config.recompile_limit}")
    started = time.perf_counter()

    print("\n1. Eager learner step (forward + learn), us per step: best, median")
    print(f"{'engine':<28} {'R':>4} {'best us':>9} {'med us':>9} {'run-steps/s (best)':>19}")
    for engine, fused in (("ForwardAccumulationLearner", False), ("FusedLearner (native, ref.)", True)):
        for runs in args.runs:
            samples = eager_baseline(runs, args.execs, args.repeats, fused)
            if samples is None:
                print(f"{engine:<28} {runs:>4}  native module not built")
                continue
            print(f"{engine:<28} {runs:>4} {us(samples)} {runs / min(samples):>19,.0f}")

    print("\n2. torch.compile of the step; each variant: two fresh processes, one shared empty inductor cache")
    rows = []
    for variant in args.variants:
        cache = os.path.join(scratch, variant)
        cold = spawn_child(variant, cache, args)
        warm = spawn_child(variant, cache, args)
        rows.append((variant, cold, warm))
        print(f"  {variant}: processes {cold[0].get('process_s', float('nan')):.0f} s (cold), "
              f"{warm[0].get('process_s', float('nan')):.0f} s (warm)", flush=True)

    print("\n2a. Compile: wall s until the first compiled step returns, and for the whole first execution"
          "\n    (19 steps, all its compiles), cold cache (1st process) / warm cache (2nd process); graphs compiled"
          "\n    in the first execution and after it, graph breaks, dynamo's recompile limit hit (cold process)")
    print(f"{'variant':<16} {'R':>4} {'step0 cold':>10} {'warm':>6} {'exec1 cold':>10} {'warm':>6} {'graphs':>6} "
          f"{'later':>5} {'breaks':>6} {'limit':>5} {'max|dp|':>8}")
    for variant, cold, warm in rows:
        for c, w in zip(cold, warm):
            if "error" in c:
                print(f"{variant:<16} {c['runs']:>4}  ERROR {c['error']}")
                continue
            ok = "error" not in w
            w0 = f"{w['first_step_s']:>6.1f}" if ok else " error"
            w1 = (f"{w['first_exec_s']:>6.1f}" if "first_exec_s" in w else f"{'-':>6}") if ok else " error"
            c1 = f"{c['first_exec_s']:>10.1f}" if "first_exec_s" in c else f"{'-':>10}"
            print(f"{variant:<16} {c['runs']:>4} {c['first_step_s']:>10.1f} {w0} "
                  f"{c1} {w1} {c['graphs_first_exec']:>6} "
                  f"{c['graphs_later']:>5} {c['breaks']:>6} {'yes' if c['limit'] else 'no':>5} "
                  f"{c['max_abs_diff']:>8.1e}")
    print("    (R = 240 runs second in the same process, after torch._dynamo.reset(); max|dp|: largest parameter"
          "\n     difference from the eager learner after 2 executions, or from pure_step eager at t = 9;"
          "\n     limit yes: a function reached recompile_limit, and dynamo runs it eagerly from then on;"
          "\n     pure-static-t9 has no execution: one shape, one compile)")

    print("\n2b. Steady state, us per step: best, median; compiled and its eager baseline timed alternately")
    print(f"{'variant':<16} {'R':>4} {'run':>4} {'compiled':>9} {'med':>9} {'eager':>9} {'med':>9} "
          f"{'speed-up':>8}  baseline")
    for variant, cold, warm in rows:
        for label, group in (("cold", cold), ("warm", warm)):
            for r in group:
                if "error" in r:
                    if label == "warm":
                        print(f"{variant:<16} {r['runs']:>4} {label:>4}  ERROR {r['error']}")
                    continue
                speed = statistics.median(r["eager"]) / statistics.median(r["compiled"])
                print(f"{variant:<16} {r['runs']:>4} {label:>4} {us(r['compiled'])} {us(r['eager'])} "
                      f"{speed:>7.2f}x  {r['eager_label']}")
    print("\n2c. Steps t of the first execution at which a graph was compiled, and dynamo's recompile reasons"
          "\n    (the first failing guard of each recompile, '== <int>' as '== N'), cold process")
    for variant, cold, _ in rows:
        for c in cold:
            if "error" not in c and "reasons" in c:
                print(f"{variant:<16} R={c['runs']:<4} compiled at: {c['steps_compiled']}")
                print(f"{'':<16} {'':<6} reasons: {c['reasons']}")

    print("\n3. Per-call floor, x + 1 on a 5-element tensor, us per call: best, median")
    floor = call_floor(args.calls, args.repeats)
    print(f"{'call':<28} {'best us':>9} {'med us':>9}")
    print(f"{'eager':<28} {us(floor['eager'])}")
    print(f"{'torch.compile':<28} {us(floor['compiled'])}   (first call, compiling: {floor['first_s']:.1f} s)")
    extra = statistics.median(floor["compiled"]) - statistics.median(floor["eager"])
    print(f"compiled - eager, medians: {extra * 1e6:.1f} us per call")

    print(f"\nTotal {time.perf_counter() - started:.0f} s")
    shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
