// The fused engine (learner.engine=fused): the learner (docs: model.md) in native
// code and, for the automata domain, the whole training and test loop (learner
// forward -> gate -> env step -> oracle -> learner update), one run per task; and the
// teacher oracle's value iteration (tsc/oracles.py), in float64 with torch's roundings.
//
// It computes what the Python engines compute: the same counter-based random
// streams (tsc/rng.py), the agreement protocol's three step cases
// (tsc/envs/automata.py), table oracles (tsc/oracles.py), the gates
// (tsc/heuristics.py, tsc/rl_gate.py) and the learner with the reference
// engine's gradient semantics (tsc/learners/iosti.py). The gradient is a backward sweep
// through the execution so far, each step with the weights it used (the kept
// graph), instead of forward sensitivities: O(t·4H·H) per step instead of
// O(t·2H·2H·4H). Everything is float32, so the numbers equal the Python engines'
// up to float rounding (tests/test_fused.py).
//
// The limits it shares with Python are defined once, in tsc/core.py: setup.py
// compiles them in as the TSC_* macros, and constants() exports what this module was
// built with (tsc/native.py refuses a module whose values differ). Which gates,
// oracles, per-run fields and random streams it implements this file declares once,
// in its claims tables below: claims() exports them, and a batch with anything else
// runs on Python's general loop (tsc/engines). Python passes each run's gate and
// oracle as the ids of these tables, and a per-run field as an array named
// "<group>.<field>"; an id this file has no code for is an error, never a silent
// default.
//
// No torch headers: tsc/engines/fused.py passes every buffer as the address of a
// contiguous tensor it owns, in a dict keyed by name, and this file never
// allocates what Python reads back.
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>
#if defined(__GNUC__) && defined(__x86_64__)
#include <immintrin.h>  // the value iteration's AVX2 pass (compiled for AVX2 only where the CPU has it)
#endif

namespace {

#if defined(__GNUC__)
#define TSC_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define TSC_ALWAYS_INLINE __forceinline
#endif

#if !defined(TSC_ABI_VERSION) || !defined(TSC_SOURCE_HASH)
#error "build fused.cpp through setup.py: it passes tsc/core.py's constants as TSC_* macros"
#endif
constexpr int ABI_VERSION = TSC_ABI_VERSION;
constexpr int MAX_HIDDEN = TSC_MAX_HIDDEN;
constexpr int MAX_ACTIONS = TSC_MAX_ACTIONS;
constexpr int MAX_MEMBERS = TSC_MAX_MEMBERS;  // oracles in a panel
constexpr int MAX_HORIZON = TSC_MAX_HORIZON;  // steps a followed answer is judged over

// ------------------------------------------------------------ random streams
constexpr uint64_t GOLDEN = 0x9E3779B97F4A7C15ULL;
constexpr uint64_t MIX1 = 0xBF58476D1CE4E5B9ULL;
constexpr uint64_t MIX2 = 0x94D049BB133111EBULL;

inline uint64_t mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * MIX1;
  z = (z ^ (z >> 27)) * MIX2;
  return z ^ (z >> 31);
}

// rng.derive_keys(seed, stream_id, copy)
inline uint64_t derive_key(uint64_t seed, uint64_t sid, uint64_t copy) {
  uint64_t z = mix64(seed * GOLDEN + 0x5DEECE66DULL);
  z = mix64(z + sid * GOLDEN + 1);
  return mix64(z + copy * GOLDEN + 1);
}

// rng.CounterRNG for one element: the n-th draw hashes (key, n).
struct Stream {
  uint64_t key = 0;
  uint64_t counter = 0;

  void reseed(uint64_t k) {
    key = k;
    counter = 0;
  }

  float uniform() {
    ++counter;
    uint64_t z = key + counter * GOLDEN;
    z = (z ^ (z >> 31)) * MIX2;
    return static_cast<float>((z >> 40) + 1) * (1.0f / 16777216.0f);
  }

  // ceil(u * count) - 1, at least 0 (u in (0, 1], count >= 0): an index below count
  static int64_t pick(float u, float count) {
    const float x = u * count;
    int64_t k = static_cast<int64_t>(x);  // x >= 0: truncation is floor
    k -= static_cast<float>(k) == x;      // ceil(x) - 1
    return k < 0 ? 0 : k;
  }

  // CounterRNG.choice: a uniform index among the true entries of mask[0..n)
  int choice(const uint8_t* mask, int n) {
    int count = 0;
    for (int j = 0; j < n; ++j) count += mask[j] != 0;
    int64_t k = pick(uniform(), static_cast<float>(count));
    int cum = 0, index = 0;
    for (int j = 0; j < n; ++j) {
      cum += mask[j] != 0;
      index += cum <= k;
    }
    return std::min(index, n - 1);
  }

  // CounterRNG.choice_from: enabled[k], k uniform in [0, count)
  int64_t choice_from(const int64_t* enabled, float count) { return enabled[pick(uniform(), count)]; }
};

// CounterRNG.categorical given its uniform draw (torch's cumsum of float32
// accumulates in double)
int categorical(const float* probs, int n, float u) {
  float cdf[MAX_ACTIONS];
  double acc = 0.0;
  for (int j = 0; j < n; ++j) {
    acc += probs[j];
    cdf[j] = static_cast<float>(acc);
  }
  const float target = u * cdf[n - 1];
  int index = 0;
  for (int j = 0; j < n; ++j) index += cdf[j] < target;
  return std::min(index, n - 1);
}

// ------------------------------------------------------------ what this module implements
// The random streams of an execution, in the order Python passes their ids (claims()).
enum StreamName { LEARNER, ENV, ORACLE, RANDOM, RL, PANEL, NUM_STREAMS };
const char* const STREAM_NAMES[NUM_STREAMS] = {"learner", "env", "oracle", "random", "rl", "panel"};

// A per-run field: its name (read as "<group>.<name>") and how it is passed: "float"
// (float32), "int" (int64), "bool" (uint8), or "choice:a|b" (int64: the index of the
// value among the choices this file implements).
struct FieldDecl {
  const char* name;
  const char* type;
};
// A gate or oracle this file implements: its name, the version of its semantics (the
// Python declaration's, tsc.plugins.Plugin.version) and the fields it reads.
struct Claim {
  const char* name;
  int version;
  std::vector<int> fields;
};

enum GateId { GATE_NONE, GATE_RANDOM, GATE_ALWAYS, GATE_ENTROPY, GATE_UTIL, GATE_RL, GATE_MARGIN, NUM_GATES };
enum GateField {
  G_AT_TEST, G_BUDGET, G_BETA, G_WEIGHTED, G_DELTA, G_EPSILON, G_ALPHA, G_GAMMA, G_REWARD_SUCCESS, G_REWARD_FAILURE,
  G_REWARD_STREAK, G_STREAK_LENGTH, G_QUERY_COST, G_VARIANT, NUM_GATE_FIELDS
};
const FieldDecl GATE_FIELDS[NUM_GATE_FIELDS] = {
    {"at_test", "bool"}, {"budget", "int"}, {"beta", "float"}, {"weighted", "bool"}, {"delta", "float"},
    {"epsilon", "float"}, {"alpha", "float"}, {"gamma", "float"}, {"reward_success", "float"},
    {"reward_failure", "float"}, {"reward_streak", "float"}, {"streak_length", "int"}, {"query_cost", "float"},
    {"variant", "choice:tabular"}};
const Claim GATES[NUM_GATES] = {
    {"none", 1, {G_AT_TEST, G_BUDGET}},
    {"random", 1, {G_AT_TEST, G_BUDGET}},
    {"always", 1, {G_AT_TEST, G_BUDGET}},
    {"entropy", 1, {G_AT_TEST, G_BUDGET, G_BETA}},
    {"util", 2, {G_AT_TEST, G_BUDGET, G_BETA, G_WEIGHTED}},
    {"rl", 2, {G_AT_TEST, G_BUDGET, G_EPSILON, G_ALPHA, G_GAMMA, G_REWARD_SUCCESS, G_REWARD_FAILURE, G_REWARD_STREAK,
               G_STREAK_LENGTH, G_QUERY_COST, G_VARIANT}},
    {"margin", 1, {G_AT_TEST, G_BUDGET, G_DELTA}},
};

enum OracleId { ORACLE_TEACHER, ORACLE_EXPERT, ORACLE_ADVERSARY, ORACLE_NOISY, ORACLE_DRIFTING, ORACLE_PANEL, NUM_ORACLES };
enum OracleField {
  O_ERROR_RATE, O_DECLINE, O_HORIZON, O_MEMORY, O_EXPLORE, O_CHOOSER, O_MEMBERS, O_FIRST, O_THEN, O_AFTER,
  NUM_ORACLE_FIELDS
};
// a panel's fields reach the loops as its own arrays (tsc.oracles.panel.native_inputs)
const FieldDecl ORACLE_FIELDS[NUM_ORACLE_FIELDS] = {
    {"error_rate", "float"}, {"decline", "bool"}, {"horizon", "int"}, {"memory", "float"}, {"explore", "float"},
    {"chooser", "choice:trust|uniform"}, {"members", "choice:teacher|expert|adversary|drifting"},
    {"first", "choice:teacher|expert|adversary"}, {"then", "choice:teacher|expert|adversary"}, {"after", "int"}};
const std::vector<int> TRUSTED = {O_ERROR_RATE, O_DECLINE, O_HORIZON, O_MEMORY};  // a table oracle's
const Claim ORACLES[NUM_ORACLES] = {
    {"teacher", 2, TRUSTED},
    {"expert", 2, TRUSTED},
    {"adversary", 2, TRUSTED},
    {"noisy", 2, TRUSTED},
    {"drifting", 2, {O_ERROR_RATE, O_DECLINE, O_HORIZON, O_MEMORY, O_FIRST, O_THEN, O_AFTER}},
    {"panel", 2, {O_ERROR_RATE, O_DECLINE, O_HORIZON, O_MEMORY, O_EXPLORE, O_CHOOSER, O_MEMBERS, O_FIRST, O_THEN,
                  O_AFTER}},
};

// ------------------------------------------------------------ the learner
struct LearnerConfig {
  int H = 5, A = 3;
  int64_t n_in = 0;  // input rows per run
  float lr = 0.1f, clip = 5.0f, forget_bias = 1.0f;
  int lookahead = 0;
  bool history = true, probs_loss = true, failure_sign = true;
  bool weighted = false;               // learner.action_weights: each action's weight as the right answer
  float action_weight[MAX_ACTIONS] = {};
};

// One run's parameters: views into the [R, ...] tensors of RNNLearner.params.
struct Params {
  float* w_in;   // [n_in, 4H]: rows are embeddings
  float* w_h;    // [4H, H]
  float* b;      // [4H]
  float* w_out;  // [A, H]
  float* b_out;  // [A]
};

// What a training step keeps for the backward sweeps of later steps (floats).
struct Layout {
  int hprev, cprev, gates, tc, wh, out, logits, wout, h, mask, sign, size;
  Layout(int H, int A) {
    const int G = 4 * H;
    int o = 0;
    hprev = o, o += H;
    cprev = o, o += H;
    gates = o, o += G;  // i, f, o, g after their nonlinearities
    tc = o, o += H;     // tanh(c)
    wh = o, o += G * H;  // the recurrent weights this step used
    out = o, o += A;     // softmax output
    logits = o, o += A;
    wout = o, o += A * H;  // the head this step used
    h = o, o += H;
    mask = o, o += A;  // enabled actions, 0/1
    sign = o, o += 1;  // the input's ±1 (0 at an execution's first step)
    size = o;
  }
};
// int fields per step: input row, action trained on, failure
constexpr int IREC = 3;

inline float sigmoid(float x) { return 1.0f / (1.0f + std::exp(-x)); }

Params params_of(float* w_in, float* w_h, float* b, float* w_out, float* b_out, const LearnerConfig& cfg, int64_t r) {
  const int H = cfg.H, A = cfg.A, G = 4 * H;
  return {w_in + r * cfg.n_in * G, w_h + r * G * H, b + r * G, w_out + r * A * H, b_out + r * A};
}

// ------------------------------------------------------------ tanh, 8 lanes at a time
// tanhf as fdlibm computes it, which is glibc's before its correctly rounded one (2.36:
// the same bits for every float32, checked; tests/test_fused.py checks a sample), every
// branch computed for 8 lanes and the right one selected:
// each lane takes exactly the scalar algorithm's operations. The rare arguments it
// leaves to the C library (|x| < 2^-25, inf, NaN). A compiler without GCC's vector
// extensions (or a build with -DTSC_NO_VECTOR) takes the C library's tanhf throughout.
#if defined(__GNUC__) && !defined(TSC_NO_VECTOR)
#define TSC_VECTOR 1
#pragma GCC diagnostic ignored "-Wpsabi"  // 32-byte vectors only inside always-inlined code (to the end)
typedef float vf8 __attribute__((vector_size(32)));
typedef int32_t vi8 __attribute__((vector_size(32)));
typedef uint32_t vu8 __attribute__((vector_size(32)));

TSC_ALWAYS_INLINE vf8 load8(const float* p) {
  vf8 v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
TSC_ALWAYS_INLINE void store8(float* p, vf8 v) { std::memcpy(p, &v, sizeof v); }
TSC_ALWAYS_INLINE vu8 bits8(vf8 f) {
  vu8 u;
  std::memcpy(&u, &f, sizeof u);
  return u;
}
TSC_ALWAYS_INLINE vf8 floats8(vu8 u) {
  vf8 f;
  std::memcpy(&f, &u, sizeof f);
  return f;
}
TSC_ALWAYS_INLINE vf8 splat8(uint32_t bits) { return floats8(vu8{} + bits); }
// lanes where m is all ones take a, the others b
TSC_ALWAYS_INLINE vf8 pick(vi8 m, vf8 a, vf8 b) {
  const vu8 mu = reinterpret_cast<vu8>(m);
  return floats8((mu & bits8(a)) | (~mu & bits8(b)));
}
TSC_ALWAYS_INLINE vi8 pick(vi8 m, vi8 a, vi8 b) { return (m & a) | (~m & b); }

// fdlibm's tanhf(x) = ±(1 - 2 / (expm1(2|x|) + 2)) for |x| >= 1, ±(-t / (t + 2)) with
// t = expm1(-2|x|) below, ±1 from 22 on; expm1f reduces its argument by k ln 2 (k = 0,
// -1 or rounded) and rebuilds 2^k (1 + expm1 of the rest) by one of four formulas.
TSC_ALWAYS_INLINE vf8 tanh_lanes(vf8 x) {
  const vf8 ln2_hi = splat8(0x3f317180u), ln2_lo = splat8(0x3717f7d1u), invln2 = splat8(0x3fb8aa3bu);
  const vf8 q1 = splat8(0xbd088889u), q2 = splat8(0x3ad00d01u), q3 = splat8(0xb8a670cdu), q4 = splat8(0x36867e54u),
            q5 = splat8(0xb457edbbu);
  const vu8 xb = bits8(x), ix = xb & 0x7fffffffu, sign = xb & 0x80000000u;
  const vf8 a = floats8(ix);
  const vi8 big = reinterpret_cast<vi8>(ix >= 0x3f800000u);
  const vf8 y = pick(big, 2.0f * a, -2.0f * a);  // expm1f's argument
  const vu8 hy = bits8(y) & 0x7fffffffu;
  const vi8 kr = __builtin_convertvector(invln2 * y + pick(big, vf8{} + 0.5f, vf8{} - 0.5f), vi8);
  const vf8 tk = __builtin_convertvector(kr, vf8);
  const vi8 none = reinterpret_cast<vi8>(hy <= 0x3eb17218u);                                  // |y| <= ln2 / 2
  const vi8 one = reinterpret_cast<vi8>(hy > 0x3eb17218u) & reinterpret_cast<vi8>(hy < 0x3f851592u);  // k = -1 (y < 0)
  const vf8 hi = pick(one, y + ln2_hi, y - tk * ln2_hi);
  const vf8 lo = pick(one, vf8{} - ln2_lo, tk * ln2_lo);
  const vf8 reduced = hi - lo;
  const vf8 xr = pick(none, y, reduced);
  const vf8 c = pick(none, vf8{}, (hi - reduced) - lo);
  const vi8 k = pick(none, vi8{}, pick(one, vi8{} - 1, kr));
  const vf8 hfx = 0.5f * xr;
  const vf8 hxs = xr * hfx;
  const vf8 r1 = 1.0f + hxs * (q1 + hxs * (q2 + hxs * (q3 + hxs * (q4 + hxs * q5))));
  const vf8 t = 3.0f - r1 * hfx;
  const vf8 e = hxs * ((r1 - t) / (6.0f - xr * t));
  const vf8 e2 = (xr * (e - c) - c) - hxs;
  const vu8 scale = reinterpret_cast<vu8>(k) << 23;            // 2^k, added to the exponent
  const vf8 p = floats8(reinterpret_cast<vu8>(127 - k) << 23);  // 2^-k
  const vf8 far = floats8(bits8(1.0f - (e2 - xr)) + scale) - 1.0f;
  const vf8 mid = floats8(bits8((1.0f - p) - (e2 - xr)) + scale);
  const vf8 high = floats8(bits8((xr - (e2 + p)) + 1.0f) + scale);
  vf8 em = pick((k <= -2) | (k > 56), far, pick(k < 23, mid, high));
  em = pick(k == 0, xr - (xr * e - hxs), pick(k == -1, 0.5f * (xr - e2) - 0.5f, em));
  const vf8 z = pick(reinterpret_cast<vi8>(ix >= 0x41b00000u), vf8{} + 1.0f,
                     pick(big, 1.0f - 2.0f / (em + 2.0f), -em / (em + 2.0f)));
  return floats8(bits8(z) ^ sign);
}

// out[0..n) = tanh(in[0..n)); in and out hold n rounded up to 8 floats.
TSC_ALWAYS_INLINE void tanh_span(const float* in, float* out, int n) {
  for (int k = 0; k < n; k += 8) {
    const vf8 x = load8(in + k);
    store8(out + k, tanh_lanes(x));
    const vu8 ix = bits8(x) & 0x7fffffffu;
    const vi8 rare = reinterpret_cast<vi8>(ix < 0x33000000u) | reinterpret_cast<vi8>(ix >= 0x7f800000u);
    for (int l = 0; l < 8 && k + l < n; ++l)
      if (rare[l]) out[k + l] = std::tanh(in[k + l]);
  }
}
#else
#define TSC_VECTOR 0
TSC_ALWAYS_INLINE void tanh_span(const float* in, float* out, int n) {
  for (int k = 0; k < n; ++k) out[k] = std::tanh(in[k]);
}
#endif

// The learner's kernels are compiled twice, for the baseline CPU and for AVX2, and the
// AVX2 ones run where the CPU has it: the same operations (nothing is contracted), so
// the same numbers. TSC_NATIVE_KERNELS=baseline runs the baseline ones (a test compares).
#if TSC_VECTOR && defined(__x86_64__)
#define TSC_KERNELS_AVX2 1
#define TSC_TARGET_AVX2 __attribute__((target("avx2")))
#else
#define TSC_KERNELS_AVX2 0
#define TSC_TARGET_AVX2
#endif

bool avx2_cpu() {
#if TSC_KERNELS_AVX2
  return __builtin_cpu_supports("avx2");
#else
  return false;
#endif
}

bool avx2_kernels() {
  static const bool yes = [] {
    const char* forced = std::getenv("TSC_NATIVE_KERNELS");
    return avx2_cpu() && !(forced && std::string(forced) == "baseline");
  }();
  return yes;
}

// One LSTM step: z = sign·w_in[row] + W_h h + b; gates i, f (forget bias inside),
// o, g; (h, c) updated in place; out = softmax(logits). With rec, the step is
// recorded for the backward sweeps.
// HS > 0: the hidden size known at compile time (the paper's 5), so that the
// small loops unroll; HS = 0: any hidden size.
template <int HS>
TSC_ALWAYS_INLINE void cell_forward_h(const LearnerConfig& cfg, const Layout& L, const Params& p, int64_t row,
                                      float sign, float* h, float* c, float* out, float* logits, float* rec) {
  const int H = HS > 0 ? HS : cfg.H, A = cfg.A, G = 4 * H;
  constexpr int PAD = 4 * MAX_HIDDEN + 8;
  float z[PAD];
  const float* win = p.w_in + row * G;
  for (int g = 0; g < G; ++g) {
    const float* w = p.w_h + g * H;
    float acc = 0.0f;
    for (int k = 0; k < H; ++k) acc += h[k] * w[k];
    z[g] = (sign * win[g] + acc) + p.b[g];
  }
  std::fill(z + G, z + G + 8, 0.0f);  // tanh_span reads up to 8 past the g gates
  if (rec) {
    std::memcpy(rec + L.hprev, h, sizeof(float) * H);
    std::memcpy(rec + L.cprev, c, sizeof(float) * H);
    std::memcpy(rec + L.wh, p.w_h, sizeof(float) * G * H);
    std::memcpy(rec + L.wout, p.w_out, sizeof(float) * A * H);
    rec[L.sign] = sign;
  }
  float ig[MAX_HIDDEN], fg[MAX_HIDDEN], og[MAX_HIDDEN], gg[MAX_HIDDEN + 8], cn[MAX_HIDDEN + 8], tc[MAX_HIDDEN + 8];
  tanh_span(z + 3 * H, gg, H);
  for (int j = 0; j < H; ++j) {
    ig[j] = sigmoid(z[j]), fg[j] = sigmoid(z[H + j] + cfg.forget_bias), og[j] = sigmoid(z[2 * H + j]);
    cn[j] = fg[j] * c[j] + ig[j] * gg[j];
  }
  std::fill(cn + H, cn + H + 8, 0.0f);
  tanh_span(cn, tc, H);
  for (int j = 0; j < H; ++j) {
    c[j] = cn[j];
    h[j] = og[j] * tc[j];
    if (rec) {
      float* gates = rec + L.gates;
      gates[j] = ig[j], gates[H + j] = fg[j], gates[2 * H + j] = og[j], gates[3 * H + j] = gg[j];
      rec[L.tc + j] = tc[j];
    }
  }
  float mx = -INFINITY;
  for (int a = 0; a < A; ++a) {
    const float* w = p.w_out + a * H;
    float acc = 0.0f;
    for (int k = 0; k < H; ++k) acc += h[k] * w[k];
    logits[a] = acc + p.b_out[a];
    mx = std::max(mx, logits[a]);
  }
  float sum = 0.0f;
  for (int a = 0; a < A; ++a) {
    out[a] = std::exp(logits[a] - mx);
    sum += out[a];
  }
  const float inv = 1.0f / sum;
  for (int a = 0; a < A; ++a) out[a] *= inv;
  if (rec) {
    std::memcpy(rec + L.out, out, sizeof(float) * A);
    std::memcpy(rec + L.logits, logits, sizeof(float) * A);
    std::memcpy(rec + L.h, h, sizeof(float) * H);
  }
}

#define TSC_CELL_ARGS                                                                                         \
  const LearnerConfig &cfg, const Layout &L, const Params &p, int64_t row, float sign, float *h, float *c, \
      float *out, float *logits, float *rec
template <int HS>
void cell_baseline(TSC_CELL_ARGS) { cell_forward_h<HS>(cfg, L, p, row, sign, h, c, out, logits, rec); }
template <int HS>
TSC_TARGET_AVX2 void cell_avx2(TSC_CELL_ARGS) { cell_forward_h<HS>(cfg, L, p, row, sign, h, c, out, logits, rec); }

void cell_forward(TSC_CELL_ARGS) {
  const bool avx2 = avx2_kernels();
  if (cfg.H == 5) return (avx2 ? cell_avx2<5> : cell_baseline<5>)(cfg, L, p, row, sign, h, c, out, logits, rec);
  (avx2 ? cell_avx2<0> : cell_baseline<0>)(cfg, L, p, row, sign, h, c, out, logits, rec);
}

// RNNLearner.act: renormalise the output over the enabled actions, sample.
int act(const float* out, const uint8_t* mask, int A, float u, float* probs) {
  float sum = 0.0f;
  for (int a = 0; a < A; ++a) {
    probs[a] = mask[a] ? out[a] : 0.0f;
    sum += probs[a];
  }
  for (int a = 0; a < A; ++a) probs[a] = probs[a] / sum;
  return categorical(probs, A, u);
}

// A worker's gradient buffers; input rows stay dense and are cleared row by
// row after use (Lunar Lander has 31,250 of them, an execution touches few).
struct Scratch {
  std::vector<float> g_in, g_wh, g_b, g_wout, g_bout;
  std::vector<uint8_t> seen;
  std::vector<int64_t> rows;
#if TSC_VECTOR
  // sweep_5's gradients by gate, [gate] and [j][gate] (zero between sweeps)
  vf8 gb[4] = {}, gwh[5][4] = {};
#endif

  explicit Scratch(const LearnerConfig& cfg) {
    const int G = 4 * cfg.H;
    g_in.assign(static_cast<size_t>(cfg.n_in) * G, 0.0f);
    seen.assign(cfg.n_in, 0);
    g_wh.assign(G * cfg.H, 0.0f);
    g_b.assign(G, 0.0f);
    g_wout.assign(cfg.A * cfg.H, 0.0f);
    g_bout.assign(cfg.A, 0.0f);
  }
};

// One calling thread's scratch, kept between calls of the step-wise entry points:
// learn() leaves its input gradient zeroed and `seen` cleared, so it is reused as it
// is (a fresh one costs an n_in x 4H zero fill per step: 2.5 MB for Lunar Lander).
Scratch& reused_scratch(const LearnerConfig& cfg) {
  static thread_local std::unique_ptr<Scratch> kept;
  static thread_local int64_t n_in = -1, H = -1, A = -1;
  if (!kept || n_in != cfg.n_in || H != cfg.H || A != cfg.A) {
    kept = std::make_unique<Scratch>(cfg);
    n_in = cfg.n_in, H = cfg.H, A = cfg.A;
  }
  return *kept;
}

// sum of squares in 8 lanes (a vectorised reduction's order)
TSC_ALWAYS_INLINE float squares(const float* v, int n) {
#if TSC_VECTOR
  vf8 lanes = {};
  int i = 0;
  for (; i + 8 <= n; i += 8) {
    const vf8 x = load8(v + i);
    lanes += x * x;
  }
  alignas(32) float lane[8];
  store8(lane, lanes);
  for (int k = 0; i < n; ++i, ++k) lane[k] += v[i] * v[i];
  return ((lane[0] + lane[4]) + (lane[1] + lane[5])) + ((lane[2] + lane[6]) + (lane[3] + lane[7]));
#else
  float lane[8] = {0, 0, 0, 0, 0, 0, 0, 0};
  int i = 0;
  for (; i + 8 <= n; i += 8)
    for (int k = 0; k < 8; ++k) lane[k] += v[i + k] * v[i + k];
  for (int k = 0; i < n; ++i, ++k) lane[k] += v[i] * v[i];
  return ((lane[0] + lane[4]) + (lane[1] + lane[5])) + ((lane[2] + lane[6]) + (lane[3] + lane[7]));
#endif
}

// The SGD step after step t of an execution whose steps 0..t are recorded:
// the lookahead loss of step p = t - L (k failures among steps p..t) is
// back-propagated through steps p, p-1, .., 0 (history) or p alone (truncated),
// each with the weights it used; the gradients of every step's use of the
// parameters are summed, clipped to global norm `clip`, and the current
// parameters take one SGD step. `active` 0: the run does not learn.
//
// This part: the loss of step `step` into the head's gradients (s.g_wout, s.g_bout)
// and dl/dh at that step (gh).
TSC_ALWAYS_INLINE void loss_gradient(const LearnerConfig& cfg, const Layout& L, const float* rec, const int32_t* irec,
                                     int t, int step, Scratch& s, float* gh) {
  const int H = cfg.H, A = cfg.A;
  const int window = cfg.lookahead + 1;
  float k = 0.0f;
  for (int q = step; q <= t; ++q) k += static_cast<float>(irec[q * IREC + 2]);
  const float* rp = rec + static_cast<size_t>(step) * L.size;
  const int chosen = irec[step * IREC + 1];
  // tsc.learners.loss_weights
  float w[MAX_ACTIONS], total = 0.0f;
  const float fw = static_cast<float>(window);
  for (int a = 0; a < A; ++a) {
    const float chosen_1h = a == chosen ? 1.0f : 0.0f;
    const float others = rp[L.mask + a] * (1.0f - chosen_1h);
    w[a] = (fw - k) / fw * chosen_1h + k / fw * others;
    if (cfg.weighted) w[a] *= cfg.action_weight[a];
    total += w[a];
  }
  // dl/dlogits
  float gy[MAX_ACTIONS], sp[MAX_ACTIONS];
  const float* y = cfg.probs_loss ? rp + L.out : rp + L.logits;
  float mx = -INFINITY, sum = 0.0f;
  for (int a = 0; a < A; ++a) mx = std::max(mx, y[a]);
  for (int a = 0; a < A; ++a) sum += (sp[a] = std::exp(y[a] - mx));
  const float inv = 1.0f / sum;
  if (cfg.probs_loss) {  // the loss takes log-softmax of the softmax output
    const float* out = rp + L.out;
    float gp[MAX_ACTIONS], dot = 0.0f;
    for (int a = 0; a < A; ++a) {
      gp[a] = -w[a] + total * (sp[a] * inv);
      dot += gp[a] * out[a];
    }
    for (int a = 0; a < A; ++a) gy[a] = out[a] * (gp[a] - dot);
  } else {
    for (int a = 0; a < A; ++a) gy[a] = -w[a] + total * (sp[a] * inv);
  }
  // the head's gradients, and dl/dh through the head that step used
  const float* hp = rp + L.h;
  const float* wout = rp + L.wout;
  for (int a = 0; a < A; ++a) {
    s.g_bout[a] = gy[a];
    for (int j = 0; j < H; ++j) s.g_wout[a * H + j] = gy[a] * hp[j];
  }
  for (int j = 0; j < H; ++j) {
    float acc = 0.0f;
    for (int a = 0; a < A; ++a) acc += gy[a] * wout[a * H + j];
    gh[j] = acc;
  }
}

// The input row step q used gets its gradient (rows seen once, in order).
TSC_ALWAYS_INLINE float* input_gradient(const int32_t* irec, int q, int G, Scratch& s) {
  const int64_t row = irec[q * IREC + 0];
  if (!s.seen[row]) {
    s.seen[row] = 1;
    s.rows.push_back(row);
  }
  return s.g_in.data() + row * G;
}

// This part: the global norm (repeated input rows summed first), the clip and the SGD
// step; the input gradient is left zeroed.
TSC_ALWAYS_INLINE void sgd_step(const LearnerConfig& cfg, const Params& p, Scratch& s) {
  const int H = cfg.H, A = cfg.A, G = 4 * H;
  float norm2 = squares(s.g_wh.data(), G * H) + squares(s.g_b.data(), G) + squares(s.g_wout.data(), A * H) +
                squares(s.g_bout.data(), A);
  for (int64_t row : s.rows) norm2 += squares(s.g_in.data() + row * G, G);
  float scale = cfg.clip / (std::sqrt(norm2) + 1e-12f);
  scale = std::min(scale, 1.0f) * cfg.lr;
  for (int n = 0; n < G * H; ++n) p.w_h[n] -= scale * s.g_wh[n];
  for (int n = 0; n < G; ++n) p.b[n] -= scale * s.g_b[n];
  for (int n = 0; n < A * H; ++n) p.w_out[n] -= scale * s.g_wout[n];
  for (int n = 0; n < A; ++n) p.b_out[n] -= scale * s.g_bout[n];
  for (int64_t row : s.rows) {
    float* gin = s.g_in.data() + row * G;
    float* win = p.w_in + row * G;
    for (int g = 0; g < G; ++g) {
      win[g] -= scale * gin[g];
      gin[g] = 0.0f;
    }
    s.seen[row] = 0;
  }
}

// The backward sweep, one element at a time (HS: as in cell_forward_h).
template <int HS>
TSC_ALWAYS_INLINE void sweep_any(const LearnerConfig& cfg, const Layout& L, const float* rec, const int32_t* irec,
                                 int step, int first, Scratch& s, float* gh) {
  const int H = HS > 0 ? HS : cfg.H, G = 4 * H;
  float gc[MAX_HIDDEN], dz[4 * MAX_HIDDEN];
  std::fill(gc, gc + H, 0.0f);
  for (int q = step; q >= first; --q) {
    const float* r = rec + static_cast<size_t>(q) * L.size;
    const float* gt = r + L.gates;
    const float* cprev = r + L.cprev;
    const float* tc = r + L.tc;
    for (int j = 0; j < H; ++j) {
      const float i = gt[j], f = gt[H + j], o = gt[2 * H + j], g = gt[3 * H + j], t2 = tc[j];
      const float dc = gc[j] + gh[j] * (o * (1.0f - t2 * t2));
      dz[j] = dc * (g * i * (1.0f - i));
      dz[H + j] = dc * (cprev[j] * f * (1.0f - f));
      dz[2 * H + j] = gh[j] * (t2 * o * (1.0f - o));
      dz[3 * H + j] = dc * (i * (1.0f - g * g));
      gc[j] = dc * f;
    }
    const float* hprev = r + L.hprev;
    for (int g = 0; g < G; ++g) {
      s.g_b[g] += dz[g];
      float* row = s.g_wh.data() + g * H;
      for (int j = 0; j < H; ++j) row[j] += dz[g] * hprev[j];
    }
    float* gin = input_gradient(irec, q, G, s);
    const float sign = r[L.sign];
    for (int g = 0; g < G; ++g) gin[g] += sign * dz[g];
    if (q > first) {  // into step q-1 through the recurrent weights step q used
      const float* wh = r + L.wh;
      for (int j = 0; j < H; ++j) gh[j] = 0.0f;
      for (int g = 0; g < G; ++g)
        for (int j = 0; j < H; ++j) gh[j] += wh[g * H + j] * dz[g];
    }
  }
}

#if TSC_VECTOR
// The same sweep for the paper's hidden size, 5, with the 5 lanes of each gate (i, f,
// o, g) in one vector: each lane takes sweep_any's operations in sweep_any's order.
// The loads read up to 3 floats past a field, inside the step's record (lanes 5..7
// are masked off); the gradients are kept by gate, the recurrent weights' transposed
// ([j][gate][lane]), and put back in place at the end.
TSC_ALWAYS_INLINE void sweep_5(const Layout& L, const float* rec, const int32_t* irec, int step, int first,
                               Scratch& s, const float* gh_in) {
  constexpr int H = 5, G = 20;
  const vi8 lanes = {-1, -1, -1, -1, -1, 0, 0, 0};
  vf8* gb = s.gb;
  vf8(*gwh)[4] = s.gwh;
  alignas(32) float dz[4][8];
  vf8 gh = pick(lanes, load8(gh_in), vf8{}), gc = {};  // gh_in holds MAX_HIDDEN + 8 floats
  for (int q = step; q >= first; --q) {
    const float* r = rec + static_cast<size_t>(q) * L.size;
    const float* gt = r + L.gates;
    const vf8 i = load8(gt), f = load8(gt + H), o = load8(gt + 2 * H), g = load8(gt + 3 * H), t2 = load8(r + L.tc);
    const vf8 cprev = load8(r + L.cprev);
    const vf8 dc = gc + gh * (o * (1.0f - t2 * t2));
    const vf8 d[4] = {dc * (g * i * (1.0f - i)), dc * (cprev * f * (1.0f - f)), gh * (t2 * o * (1.0f - o)),
                      dc * (i * (1.0f - g * g))};
    gc = pick(lanes, dc * f, vf8{});
    const float* hprev = r + L.hprev;
    for (int k = 0; k < 4; ++k) {
      store8(dz[k], d[k]);
      gb[k] += d[k];
      for (int j = 0; j < H; ++j) gwh[j][k] += d[k] * hprev[j];
    }
    float* gin = input_gradient(irec, q, G, s);
    const float sign = r[L.sign];
    for (int k = 0; k < 4; ++k)
      for (int j = 0; j < H; ++j) gin[k * H + j] += sign * dz[k][j];
    if (q > first) {
      const float* wh = r + L.wh;
      vf8 acc = {};
      for (int k = 0; k < 4; ++k)
        for (int j = 0; j < H; ++j) acc += load8(wh + (k * H + j) * H) * dz[k][j];
      gh = pick(lanes, acc, vf8{});
    }
  }
  for (int k = 0; k < 4; ++k) {
    for (int l = 0; l < H; ++l) s.g_b[k * H + l] = gb[k][l];
    gb[k] = vf8{};
  }
  for (int j = 0; j < H; ++j)
    for (int k = 0; k < 4; ++k) {
      for (int l = 0; l < H; ++l) s.g_wh[(k * H + l) * H + j] = gwh[j][k][l];
      gwh[j][k] = vf8{};
    }
}
#endif

// VEC: the hidden size 5's sweep in vectors (sweep_5)
template <int HS, bool VEC>
TSC_ALWAYS_INLINE void learn_h(const LearnerConfig& cfg, const Layout& L, const Params& p, const float* rec,
                               const int32_t* irec, int t, bool active, Scratch& s) {
  const int step = t - cfg.lookahead;
  if (step < 0 || !active) return;  // an inactive run's update adds exactly zero
  float gh[MAX_HIDDEN + 8];
  std::fill(gh + cfg.H, gh + cfg.H + 8, 0.0f);
  loss_gradient(cfg, L, rec, irec, t, step, s, gh);
  s.rows.clear();
  const int first = cfg.history ? 0 : step;
#if TSC_VECTOR
  if constexpr (HS == 5 && VEC) {
    sweep_5(L, rec, irec, step, first, s, gh);
  } else
#endif
  {
    std::fill(s.g_wh.begin(), s.g_wh.end(), 0.0f);
    std::fill(s.g_b.begin(), s.g_b.end(), 0.0f);
    sweep_any<HS>(cfg, L, rec, irec, step, first, s, gh);
  }
  sgd_step(cfg, p, s);
}

#define TSC_LEARN_ARGS                                                                                           \
  const LearnerConfig &cfg, const Layout &L, const Params &p, const float *rec, const int32_t *irec, int t, \
      bool active, Scratch &s
template <int HS>
void learn_baseline(TSC_LEARN_ARGS) { learn_h<HS, false>(cfg, L, p, rec, irec, t, active, s); }
template <int HS>
TSC_TARGET_AVX2 void learn_avx2(TSC_LEARN_ARGS) { learn_h<HS, true>(cfg, L, p, rec, irec, t, active, s); }

void learn(TSC_LEARN_ARGS) {
  const bool avx2 = avx2_kernels();
  if (cfg.H == 5) return (avx2 ? learn_avx2<5> : learn_baseline<5>)(cfg, L, p, rec, irec, t, active, s);
  (avx2 ? learn_avx2<0> : learn_baseline<0>)(cfg, L, p, rec, irec, t, active, s);
}

// ------------------------------------------------------------ workers
template <typename F>
void parallel_for(int64_t n, int threads, const LearnerConfig& cfg, F fn) {
  threads = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>(threads, n)));
  if (threads == 1) {
    Scratch s(cfg);
    for (int64_t i = 0; i < n; ++i) fn(i, s);
    return;
  }
  std::atomic<int64_t> next{0};
  std::vector<std::thread> pool;
  for (int w = 0; w < threads; ++w)
    pool.emplace_back([&] {
      Scratch s(cfg);
      for (int64_t i = next++; i < n; i = next++) fn(i, s);
    });
  for (auto& th : pool) th.join();
}

// ------------------------------------------------------------ runs: oracle, gate, updates
// What the runs of a batch bring, whatever the domain (views into tensors).
struct Runs {
  LearnerConfig cfg;
  int64_t R = 0, SC = 0, SE = 0;  // the control / black-box states the oracle tables index
  int threads = 1;
  const uint8_t* oracle;  // [tables, SC, SE, A]: each table's answer sets
  // per run: its gate and oracle (ids of GATES, ORACLES), their fields ([R] arrays)
  const int64_t *seed, *gate, *oracle_id, *oracle_table, *num_states, *offset;
  const uint8_t *learns, *uniform;
  const void* gate_field[NUM_GATE_FIELDS];
  const void* oracle_field[NUM_ORACLE_FIELDS];
  // parameters, [R, ...]
  float *w_in, *w_h, *b, *w_out, *b_out;
  float* q;  // [R, 2, SC]: the RL gate's Q-table, or null
  // panels of oracles (tsc.oracles.panel.PanelSpec), per run; panel[r] = 0: the table oracle_table[r]
  const uint8_t *panel, *uniform_chooser, *decline;
  const int64_t *members, *horizon;           // [R]
  const int64_t *first, *then, *after;        // [R, MAX_MEMBERS]: a member's table, after `after` queries `then`
  const float *memory, *explore;              // [R]
  float* trust;                               // [R, MAX_MEMBERS, 2]: successes, failures after following (learned)
  int64_t* asked;                             // [R, MAX_MEMBERS]: queries a member answered in training
  // a gate or oracle id with no code below (a claims table ahead of the code): set by
  // the loops, raised by the caller once they are done
  std::shared_ptr<std::atomic<int>> missing = std::make_shared<std::atomic<int>>(-1);

  Params params(int64_t r) const { return params_of(w_in, w_h, b, w_out, b_out, cfg, r); }
  float gate_f(GateField f, int64_t r) const { return static_cast<const float*>(gate_field[f])[r]; }
  int64_t gate_i(GateField f, int64_t r) const { return static_cast<const int64_t*>(gate_field[f])[r]; }
  bool gate_b(GateField f, int64_t r) const { return static_cast<const uint8_t*>(gate_field[f])[r] != 0; }
  float oracle_f(OracleField f, int64_t r) const { return static_cast<const float*>(oracle_field[f])[r]; }
};

// A followed answer, judged by the outcomes of the next `horizon` steps.
struct Window {
  int64_t member;
  int32_t steps, failures;
};

// One copy's state through an execution.
struct Copy {
  Stream st[NUM_STREAMS];
  float h[MAX_HIDDEN], c[MAX_HIDDEN];
  int64_t used, streak, t;
  Window windows[MAX_HORIZON];  // open windows, oldest first
  int open;

  // Trainer.reseed + learner.begin + gate.begin: the streams of (run seed, phase, copy)
  void begin(uint64_t seed, const int64_t* sids, int64_t copy) {
    for (int k = 0; k < NUM_STREAMS; ++k) st[k].reseed(derive_key(seed, sids[k], copy));
    std::fill(h, h + MAX_HIDDEN, 0.0f);
    std::fill(c, c + MAX_HIDDEN, 0.0f);
    used = streak = t = 0;
    open = 0;
  }
};

// OracleTransform._inject: one answer drawn from an oracle's set (3 draws).
int64_t table_answer(const Runs& m, int64_t r, int64_t table, int64_t c, int64_t e, Stream& rng) {
  const int A = m.cfg.A;
  const uint8_t* available = m.oracle + ((table * m.SC + c) * m.SE + e) * A;
  uint8_t wrong[MAX_ACTIONS];
  bool any_wrong = false;
  for (int a = 0; a < A; ++a) any_wrong |= (wrong[a] = !available[a]) != 0;
  const int64_t answer = rng.choice(available, A);
  const bool errs = (rng.uniform() < m.oracle_f(O_ERROR_RATE, r)) && any_wrong;
  const int64_t other = rng.choice(wrong, A);
  return errs ? other : answer;
}

// OracleTransform: every claimed oracle's answer is its table's (a panel replaces it below).
int64_t oracle_answer(const Runs& m, int64_t r, int64_t c, int64_t e, Stream& rng) {
  switch (m.oracle_id[r]) {
    case ORACLE_TEACHER:
    case ORACLE_EXPERT:
    case ORACLE_ADVERSARY:
    case ORACLE_NOISY:
    case ORACLE_DRIFTING:
    case ORACLE_PANEL:
      return table_answer(m, r, m.oracle_table[r], c, e, rng);
    default:
      *m.missing = static_cast<int>(NUM_GATES + m.oracle_id[r]);
      return 0;
  }
}

// tsc.panel: a member's trust, the mean of a Beta(1 + successes, 1 + failures)
double trust_of(const Runs& m, int64_t r, int64_t i) {
  const float* t = m.trust + (r * MAX_MEMBERS + i) * 2;
  return (static_cast<double>(t[0]) + 1.0) / (static_cast<double>(t[0]) + static_cast<double>(t[1]) + 2.0);
}

// The member to ask: the highest trust with an exploration bonus in training (UCB),
// or a uniform draw; both draw from the panel stream at every step (lock-step).
int64_t choose(const Runs& m, int64_t r, Stream& rng, bool train) {
  const int64_t n = m.members[r];
  uint8_t all[MAX_MEMBERS] = {1, 1, 1, 1};
  const int64_t drawn = rng.choice(all, static_cast<int>(n));
  if (m.uniform_chooser[r]) return drawn;
  double total = 0.0;
  for (int64_t i = 0; i < n; ++i) {
    const float* t = m.trust + (r * MAX_MEMBERS + i) * 2;
    total += static_cast<double>(t[0]) + static_cast<double>(t[1]);
  }
  int64_t best = 0;
  double best_score = -INFINITY;
  for (int64_t i = 0; i < n; ++i) {
    const float* t = m.trust + (r * MAX_MEMBERS + i) * 2;
    const double judged = static_cast<double>(t[0]) + static_cast<double>(t[1]);
    double score = trust_of(m, r, i);
    if (train) score += static_cast<double>(m.explore[r]) * std::sqrt(2.0 * std::log(1.0 + total) / (1.0 + judged));
    if (score > best_score) best = i, best_score = score;
  }
  return best;
}

// A closed window updates its member's trust (older evidence discounted by `memory`).
void judge(const Runs& m, int64_t r, const Window& w) {
  float* t = m.trust + (r * MAX_MEMBERS + w.member) * 2;
  t[0] = m.memory[r] * t[0] + static_cast<float>(w.steps - w.failures);
  t[1] = m.memory[r] * t[1] + static_cast<float>(w.failures);
}

// The step's outcome goes to every open window; the full ones close, oldest first.
void observe(const Runs& m, int64_t r, Copy& k, bool success) {
  for (int i = 0; i < k.open; ++i) {
    k.windows[i].steps += 1;
    k.windows[i].failures += success ? 0 : 1;
  }
  int closed = 0;
  while (closed < k.open && k.windows[closed].steps >= m.horizon[r]) judge(m, r, k.windows[closed++]);
  for (int i = closed; i < k.open; ++i) k.windows[i - closed] = k.windows[i];
  k.open -= closed;
}

// An execution's end closes its open windows, judged on the steps they saw.
void close_windows(const Runs& m, int64_t r, Copy& k) {
  for (int i = 0; i < k.open; ++i) judge(m, r, k.windows[i]);
  k.open = 0;
}

struct Decision {
  int64_t action = 0, learned = 0, answer = 0, rl_choice = 0, row = 0, control = 0, member = -1;
  bool query = false, followed = true;
};

// The general loop's policy on one copy, before the env step: the learner's
// forward and sampled action, the oracle's answer for this state, the gate
// (at_test, budget) and the executed action. `rec`: this step's record (train).
Decision decide(const Runs& m, const Layout& L, int64_t r, Copy& k, int64_t control, int64_t black_box, int64_t last,
                bool failed, const uint8_t* mask, bool train, float* rec) {
  const LearnerConfig& cfg = m.cfg;
  const int A = cfg.A;
  Decision d;
  d.control = control;
  d.row = last * m.num_states[r] + (control - m.offset[r]);
  const float sign = k.t == 0 ? 0.0f : ((failed && cfg.failure_sign) ? -1.0f : 1.0f);
  float out[MAX_ACTIONS], logits[MAX_ACTIONS], probs[MAX_ACTIONS];
  cell_forward(cfg, L, m.params(r), d.row, sign, k.h, k.c, out, logits, rec);
  if (rec)
    for (int a = 0; a < A; ++a) rec[L.mask + a] = mask[a] ? 1.0f : 0.0f;
  d.learned = act(out, mask, A, k.st[LEARNER].uniform(), probs);
  d.answer = oracle_answer(m, r, control, black_box, k.st[ORACLE]);
  bool wants = false;
  switch (m.gate[r]) {  // tsc.gates: each gate's module
    case GATE_NONE:
    case GATE_RANDOM:
      break;
    case GATE_ALWAYS:
      wants = true;
      break;
    case GATE_ENTROPY: {  // EntropyQuery
      float h_now = 0.0f, unexecutable = 0.0f;
      int enabled = 0;
      for (int a = 0; a < A; ++a) {
        h_now += probs[a] * std::log2(std::max(probs[a], 1e-30f));
        enabled += mask[a] != 0;
        unexecutable += mask[a] ? 0.0f : out[a];
      }
      wants = -h_now - unexecutable * std::log2(static_cast<float>(enabled)) > m.gate_f(G_BETA, r);
      break;
    }
    case GATE_UTIL:  // UtilQuery
      if (m.gate_b(G_WEIGHTED, r)) {  // the expected cost of the learned action being wrong, in the Python order
        float risk = 0.0f;
        for (int a = 0; a < A; ++a)
          risk += a == d.learned ? 0.0f : probs[a] * (cfg.weighted ? cfg.action_weight[a] : 1.0f);
        wants = risk >= 1.0f - m.gate_f(G_BETA, r);
      } else {
        wants = probs[d.learned] <= m.gate_f(G_BETA, r);
      }
      break;
    case GATE_RL: {  // RLGate: greedy (ties keep the learned action), ε-greedy in training
      const float* q = m.q + r * 2 * m.SC;
      d.rl_choice = q[m.SC + control] > q[control] ? 1 : 0;
      if (train) {
        const bool explore = k.st[RL].uniform() < m.gate_f(G_EPSILON, r);
        static const uint8_t both[2] = {1, 1};
        const int64_t random_choice = k.st[RL].choice(both, 2);
        d.rl_choice = explore ? random_choice : d.rl_choice;
      }
      wants = d.rl_choice == 1;
      break;
    }
    case GATE_MARGIN: {  // MarginQuery: the two largest probabilities (torch.topk keeps ties)
      float first = -INFINITY, second = -INFINITY;
      for (int a = 0; a < A; ++a) {
        if (probs[a] > first) {
          second = first;
          first = probs[a];
        } else if (probs[a] > second) {
          second = probs[a];
        }
      }
      const float margin = A < 2 ? 1.0f : first - second;
      wants = margin < m.gate_f(G_DELTA, r);
      break;
    }
    default:  // a claimed gate without code here: the loop's caller raises
      *m.missing = static_cast<int>(m.gate[r]);
      break;
  }
  const int64_t budget = m.gate_i(G_BUDGET, r);
  d.query = wants && (train || m.gate_b(G_AT_TEST, r)) && (budget < 0 || k.used < budget);
  k.used += d.query;
  if (m.panel[r]) {  // tsc.oracles.panel.PanelOracle: whom to ask, its answer, whether to follow it
    const int64_t member = choose(m, r, k.st[PANEL], train);
    const int64_t slot = r * MAX_MEMBERS + member;
    const int64_t table = (m.after[slot] >= 0 && m.asked[slot] >= m.after[slot]) ? m.then[slot] : m.first[slot];
    const int64_t answer = table_answer(m, r, table, control, black_box, k.st[PANEL]);
    if (d.query) {
      d.member = member, d.answer = answer;
      d.followed = !(m.decline[r] && trust_of(m, r, member) < 0.5);
    }
  }
  const int64_t uniform = k.st[RANDOM].choice(mask, A);  // ActionSelector
  d.action = m.uniform[r] ? uniform : ((d.query && d.followed) ? d.answer : d.learned);
  return d;
}

// After the env step (train), for a copy that was still running: the learner's SGD
// step on the recorded action, the RL gate's tabular Q-learning update, and a panel's
// query count and trust (a finished copy's steps count for nothing).
void update(const Runs& m, const Layout& L, int64_t r, Copy& k, const Decision& d, int64_t recorded, bool success,
            int64_t next_control, bool alive, const float* rec, int32_t* irec, Scratch& s) {
  int32_t* it = irec + k.t * IREC;
  it[0] = static_cast<int32_t>(d.row), it[1] = static_cast<int32_t>(recorded), it[2] = success ? 0 : 1;
  learn(m.cfg, L, m.params(r), rec, irec, static_cast<int>(k.t), m.learns[r] && alive, s);
  if (m.gate[r] == GATE_RL) {
    k.streak = success ? k.streak + 1 : 0;
    if (alive) {
      float* q = m.q + r * 2 * m.SC;
      float reward = success ? m.gate_f(G_REWARD_SUCCESS, r) : m.gate_f(G_REWARD_FAILURE, r);
      reward = reward + (k.streak >= m.gate_i(G_STREAK_LENGTH, r) ? m.gate_f(G_REWARD_STREAK, r) : 0.0f);
      reward = reward - (d.query ? 1.0f : 0.0f) * m.gate_f(G_QUERY_COST, r);
      const float target = reward + m.gate_f(G_GAMMA, r) * std::max(q[next_control], q[m.SC + next_control]);
      float& value = q[d.rl_choice * m.SC + d.control];
      value += m.gate_f(G_ALPHA, r) * (target - value);
    }
  }
  if (m.panel[r] && alive) {
    if (d.query && d.member >= 0) {
      m.asked[r * MAX_MEMBERS + d.member] += 1;
      if (d.followed && k.open < MAX_HORIZON) k.windows[k.open++] = {d.member, 0, 0};
    }
    observe(m, r, k, success);
  }
}
// ------------------------------------------------------------ the automata loop
// The agreement protocol's tables (a disjoint union in mixed batches).
struct Agreement {
  const int64_t *control_next, *black_box_next;        // [SC, A], [SE, A]; -1: not enabled
  const int64_t *control_enabled, *black_box_enabled;  // [S, A]: enabled actions first
  const float *control_count, *black_box_count;        // [S]
  const uint8_t* control_mask;                         // [SC, A]
  const int64_t *initial_control, *initial_black_box;  // per run
};

struct Counts {
  int64_t failures = 0, queries = 0, steps = 0;
};

struct Transition {
  int64_t control, black_box, recorded;
  bool success;
};

// SharedAutomataEnv._step for one copy (2 draws of its env stream).
inline Transition agreement(const Agreement& g, int64_t A, int64_t control, int64_t black_box, int64_t action,
                            Stream& rng) {
  const int64_t control_target = g.control_next[control * A + action];
  const int64_t black_box_target = g.black_box_next[black_box * A + action];
  const bool control_ok = control_target >= 0, black_box_ok = black_box_target >= 0;
  const bool success = control_ok && black_box_ok;
  const int64_t own = rng.choice_from(g.black_box_enabled + black_box * A, g.black_box_count[black_box]);
  const int64_t black_box_own = g.black_box_next[black_box * A + own];
  const int64_t own_control = rng.choice_from(g.control_enabled + control * A, g.control_count[control]);
  const bool moves_by_action = success || (!control_ok && black_box_ok);
  return {success ? control_target : control, moves_by_action ? black_box_target : black_box_own,
          control_ok ? action : own_control,  // case 3: a draw of the control's own
          success};
}

// One execution of run r's copy `copy` (train: one copy, learning).
Counts execute(const Runs& m, const Agreement& g, int64_t r, int64_t length, const int64_t* sids, int64_t copy,
               bool train, std::vector<float>& rec, std::vector<int32_t>& irec, Scratch& s) {
  const int A = m.cfg.A;
  const Layout L(m.cfg.H, A);
  if (train && rec.size() < static_cast<size_t>(length) * L.size) {
    rec.resize(static_cast<size_t>(length) * L.size);
    irec.resize(static_cast<size_t>(length) * IREC);
  }
  Copy k;
  k.begin(m.seed[r], sids, copy);
  int64_t control = g.initial_control[r], black_box = g.initial_black_box[r], last = 0;
  bool failed = false;
  Counts n;
  for (; k.t < length; ++k.t) {
    float* rt = train ? rec.data() + static_cast<size_t>(k.t) * L.size : nullptr;
    const Decision d = decide(m, L, r, k, control, black_box, last, failed, g.control_mask + control * A, train, rt);
    const Transition tr = agreement(g, A, control, black_box, d.action, k.st[ENV]);
    if (train) update(m, L, r, k, d, tr.recorded, tr.success, tr.control, true, rec.data(), irec.data(), s);
    n.failures += !tr.success;
    n.queries += d.query;
    n.steps += 1;
    control = tr.control, black_box = tr.black_box, last = tr.recorded, failed = !tr.success;
  }
  if (train && m.panel[r]) close_windows(m, r, k);
  return n;
}

// ------------------------------------------------------------ Python glue
struct Args {
  PyObject* dict;

  PyObject* item(const char* name) const {
    PyObject* v = PyDict_GetItemString(dict, name);
    if (!v) throw std::invalid_argument(std::string("fused engine: missing argument '") + name + "'");
    return v;
  }
  int64_t i(const char* name) const {
    int64_t v = PyLong_AsLongLong(item(name));
    if (PyErr_Occurred()) throw std::invalid_argument(std::string("fused engine: '") + name + "' is not an int");
    return v;
  }
  double d(const char* name) const {
    double v = PyFloat_AsDouble(item(name));
    if (PyErr_Occurred()) throw std::invalid_argument(std::string("fused engine: '") + name + "' is not a float");
    return v;
  }
  float f(const char* name) const {
    double v = PyFloat_AsDouble(item(name));
    if (PyErr_Occurred()) throw std::invalid_argument(std::string("fused engine: '") + name + "' is not a float");
    return static_cast<float>(v);
  }
  template <typename T>
  T* ptr(const char* name, bool optional = false) const {
    PyObject* v = PyDict_GetItemString(dict, name);
    if (!v || v == Py_None) {
      if (optional) return nullptr;
      throw std::invalid_argument(std::string("fused engine: missing buffer '") + name + "'");
    }
    void* p = PyLong_AsVoidPtr(v);
    if (PyErr_Occurred()) throw std::invalid_argument(std::string("fused engine: '") + name + "' is not an address");
    return static_cast<T*>(p);
  }
};

LearnerConfig learner_config(const Args& a) {
  LearnerConfig cfg;
  cfg.H = static_cast<int>(a.i("hidden_size"));
  cfg.A = static_cast<int>(a.i("num_actions"));
  cfg.n_in = a.i("num_inputs");
  cfg.lr = a.f("lr");
  cfg.clip = a.f("clip_norm");
  cfg.forget_bias = a.f("forget_bias");
  cfg.lookahead = static_cast<int>(a.i("lookahead"));
  cfg.history = a.i("history") != 0;
  cfg.probs_loss = a.i("probs_loss") != 0;
  cfg.failure_sign = a.i("failure_sign") != 0;
  if (cfg.H < 1 || cfg.H > MAX_HIDDEN) throw std::invalid_argument("fused engine: hidden_size must be in [1, 64]");
  if (cfg.A < 1 || cfg.A > MAX_ACTIONS) throw std::invalid_argument("fused engine: at most 16 actions");
  if (const float* weights = a.ptr<float>("action_weights", true)) {
    cfg.weighted = true;
    std::copy(weights, weights + cfg.A, cfg.action_weight);
  }
  return cfg;
}

void params_from(const Args& a, float*& w_in, float*& w_h, float*& b, float*& w_out, float*& b_out) {
  w_in = a.ptr<float>("w_input");
  w_h = a.ptr<float>("w_hidden");
  b = a.ptr<float>("bias");
  w_out = a.ptr<float>("w_out");
  b_out = a.ptr<float>("b_out");
}

Runs runs_of(const Args& a) {
  Runs m;
  m.cfg = learner_config(a);
  m.R = a.i("runs");
  m.SC = a.i("control_states");
  m.SE = a.i("black_box_states");
  m.threads = static_cast<int>(a.i("threads"));
  m.oracle = a.ptr<uint8_t>("oracle_tables");
  m.seed = a.ptr<int64_t>("seed");
  m.gate = a.ptr<int64_t>("gate");
  m.oracle_id = a.ptr<int64_t>("oracle");
  m.oracle_table = a.ptr<int64_t>("oracle_table");
  m.num_states = a.ptr<int64_t>("num_states");
  m.offset = a.ptr<int64_t>("offset");
  m.learns = a.ptr<uint8_t>("learns");
  m.uniform = a.ptr<uint8_t>("uniform");
  for (int f = 0; f < NUM_GATE_FIELDS; ++f)
    m.gate_field[f] = a.ptr<void>((std::string("heuristic.") + GATE_FIELDS[f].name).c_str());
  for (int f = 0; f < NUM_ORACLE_FIELDS; ++f)
    m.oracle_field[f] = a.ptr<void>((std::string("oracle.") + ORACLE_FIELDS[f].name).c_str());
  params_from(a, m.w_in, m.w_h, m.b, m.w_out, m.b_out);
  m.q = a.ptr<float>("q_table", true);
  m.panel = a.ptr<uint8_t>("panel");
  m.uniform_chooser = a.ptr<uint8_t>("uniform_chooser");
  m.decline = a.ptr<uint8_t>("decline");
  m.members = a.ptr<int64_t>("members");
  m.horizon = a.ptr<int64_t>("horizon");
  m.first = a.ptr<int64_t>("member_first");
  m.then = a.ptr<int64_t>("member_then");
  m.after = a.ptr<int64_t>("member_after");
  m.memory = a.ptr<float>("memory");
  m.explore = a.ptr<float>("explore");
  m.trust = a.ptr<float>("trust");
  m.asked = a.ptr<int64_t>("asked");
  for (int64_t r = 0; r < m.R; ++r) {
    if (m.gate[r] < 0 || m.gate[r] >= NUM_GATES)
      throw std::invalid_argument("fused engine: gate id " + std::to_string(m.gate[r]) + " is not one of this module's");
    if (m.oracle_id[r] < 0 || m.oracle_id[r] >= NUM_ORACLES)
      throw std::invalid_argument("fused engine: oracle id " + std::to_string(m.oracle_id[r]) +
                                  " is not one of this module's");
    if (m.gate[r] == GATE_RL && !m.q) throw std::invalid_argument("fused engine: an rl run needs q_table");
    if (m.panel[r] && (m.members[r] < 1 || m.members[r] > MAX_MEMBERS || m.horizon[r] < 1 || m.horizon[r] > MAX_HORIZON))
      throw std::invalid_argument("fused engine: a panel has 1 to " + std::to_string(MAX_MEMBERS) +
                                  " members and a horizon of 1 to " + std::to_string(MAX_HORIZON) + " steps");
  }
  return m;
}

// A gate or oracle the claims tables name but the code above does not implement.
void raise_missing(const Runs& m) {
  const int id = *m.missing;
  if (id < 0) return;
  const std::string what = id < NUM_GATES ? std::string("gate '") + GATES[id].name
                                          : std::string("oracle '") + ORACLES[id - NUM_GATES].name;
  throw std::logic_error("fused engine: " + what + "' is claimed by this module but has no code in decide()");
}

Agreement agreement_of(const Args& a) {
  Agreement g;
  g.control_next = a.ptr<int64_t>("control_next");
  g.black_box_next = a.ptr<int64_t>("black_box_next");
  g.control_enabled = a.ptr<int64_t>("control_enabled");
  g.black_box_enabled = a.ptr<int64_t>("black_box_enabled");
  g.control_count = a.ptr<float>("control_count");
  g.black_box_count = a.ptr<float>("black_box_count");
  g.control_mask = a.ptr<uint8_t>("control_mask");
  g.initial_control = a.ptr<int64_t>("initial_control", true);
  g.initial_black_box = a.ptr<int64_t>("initial_black_box", true);
  return g;
}

template <typename F>
PyObject* guarded(PyObject* args, F fn) {
  PyObject* d = nullptr;
  if (!PyArg_ParseTuple(args, "O!", &PyDict_Type, &d)) return nullptr;
  try {
    fn(Args{d});
  } catch (const std::exception& err) {
    if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, err.what());
    return nullptr;
  }
  Py_RETURN_NONE;
}

// train_executions(args): `count` executions of the schedule for every run.
// lengths [count]; stream_ids [count, 5]; counts_out [R, 3] (failures, queries,
// steps), added to.
PyObject* train_executions(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Runs m = runs_of(a);
    const Agreement g = agreement_of(a);
    const int64_t count = a.i("count");
    const int64_t* lengths = a.ptr<int64_t>("lengths");
    const int64_t* sids = a.ptr<int64_t>("stream_ids");
    int64_t* counts = a.ptr<int64_t>("counts_out");
    Py_BEGIN_ALLOW_THREADS
    parallel_for(m.R, m.threads, m.cfg, [&](int64_t r, Scratch& s) {
      std::vector<float> rec;
      std::vector<int32_t> irec;
      for (int64_t e = 0; e < count; ++e) {
        const Counts n = execute(m, g, r, lengths[e], sids + e * NUM_STREAMS, 0, true, rec, irec, s);
        counts[r * 3 + 0] += n.failures, counts[r * 3 + 1] += n.queries, counts[r * 3 + 2] += n.steps;
      }
    });
    Py_END_ALLOW_THREADS
    raise_missing(m);
  });
}

// test_executions(args): `copies` executions of `steps` steps per run with the
// frozen learner. stream_ids [5]; counts_out [R, copies, 3].
PyObject* test_executions(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Runs m = runs_of(a);
    const Agreement g = agreement_of(a);
    const int64_t copies = a.i("copies"), steps = a.i("steps");
    const int64_t* sids = a.ptr<int64_t>("stream_ids");
    int64_t* counts = a.ptr<int64_t>("counts_out");
    Py_BEGIN_ALLOW_THREADS
    parallel_for(m.R * copies, m.threads, m.cfg, [&](int64_t n, Scratch& s) {
      std::vector<float> rec;
      std::vector<int32_t> irec;
      const Counts out = execute(m, g, n / copies, steps, sids, n % copies, false, rec, irec, s);
      counts[n * 3 + 0] = out.failures, counts[n * 3 + 1] = out.queries, counts[n * 3 + 2] = out.steps;
    });
    Py_END_ALLOW_THREADS
    raise_missing(m);
  });
}

// ------------------------------------------------------------ envs stepped in Python
// A domain whose env steps in Python (Lunar Lander) keeps the policy and the
// updates here: N = R·C copies in lock-step, their Copy states in a byte
// buffer Python allocates (copy_size() bytes each).
struct Batch {
  Runs m;
  int64_t C, T;
  Copy* copies;
  float* rec;      // [N, T, size] (train) or null
  int32_t* irec;   // [N, T, 3]
};

Batch batch_of(const Args& a) {
  Batch b{runs_of(a), a.i("copies"), a.i("max_steps"), a.ptr<Copy>("copy_states"), a.ptr<float>("records", true),
          a.ptr<int32_t>("int_records", true)};
  return b;
}

// copies_begin(args): a new execution of every copy; stream_ids [5].
PyObject* copies_begin(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Batch b = batch_of(a);
    const int64_t* sids = a.ptr<int64_t>("stream_ids");
    for (int64_t n = 0; n < b.m.R * b.C; ++n) b.copies[n].begin(b.m.seed[n / b.C], sids, n % b.C);
  });
}

// copies_end(args): an execution's end (training): open windows are judged.
PyObject* copies_end(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Batch b = batch_of(a);
    for (int64_t n = 0; n < b.m.R * b.C; ++n)
      if (b.m.panel[n / b.C]) close_windows(b.m, n / b.C, b.copies[n]);
  });
}

// policy_step(args): control_state, black_box_state, last_action [N] (int64),
// failure [N], mask [N, A] (uint8), train -> action, learned, answer, rl_choice,
// row [N] (int64), query [N] (uint8).
PyObject* policy_step(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Batch b = batch_of(a);
    const Layout L(b.m.cfg.H, b.m.cfg.A);
    const bool train = a.i("train") != 0;
    if (train && (!b.rec || b.C != 1)) throw std::invalid_argument("fused engine: training needs records, one copy per run");
    const int64_t *control = a.ptr<int64_t>("control_state"), *black_box = a.ptr<int64_t>("black_box_state");
    const int64_t* last = a.ptr<int64_t>("last_action");
    const uint8_t *failure = a.ptr<uint8_t>("failure"), *mask = a.ptr<uint8_t>("mask");
    int64_t *action = a.ptr<int64_t>("action_out"), *learned = a.ptr<int64_t>("learned_out");
    int64_t *answer = a.ptr<int64_t>("answer_out"), *rl_choice = a.ptr<int64_t>("rl_choice_out");
    int64_t* row = a.ptr<int64_t>("row_out");
    int64_t* member = a.ptr<int64_t>("member_out");
    uint8_t* query = a.ptr<uint8_t>("query_out");
    uint8_t* followed = a.ptr<uint8_t>("followed_out");
    for (int64_t n = 0; n < b.m.R * b.C; ++n) {
      Copy& k = b.copies[n];
      if (train && k.t >= b.T) throw std::invalid_argument("fused engine: execution longer than its record buffers");
      float* rt = train ? b.rec + (n * b.T + k.t) * L.size : nullptr;
      const Decision d = decide(b.m, L, n / b.C, k, control[n], black_box[n], last[n], failure[n] != 0,
                                mask + n * b.m.cfg.A, train, rt);
      action[n] = d.action, learned[n] = d.learned, answer[n] = d.answer, rl_choice[n] = d.rl_choice;
      row[n] = d.row, query[n] = d.query, member[n] = d.member, followed[n] = d.followed;
      if (!train) ++k.t;
    }
    raise_missing(b.m);
  });
}

// update_step(args) after the env step (train): recorded, next_state [N]
// (int64), failure, alive [N] (uint8), and the step's decisions (row,
// rl_choice, query, control_state).
PyObject* update_step(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Batch b = batch_of(a);
    if (!b.rec || !b.irec || b.C != 1) throw std::invalid_argument("fused engine: learning needs records, one copy per run");
    const Layout L(b.m.cfg.H, b.m.cfg.A);
    const int64_t *recorded = a.ptr<int64_t>("recorded"), *next_state = a.ptr<int64_t>("next_state");
    const int64_t *row = a.ptr<int64_t>("row"), *rl_choice = a.ptr<int64_t>("rl_choice");
    const int64_t* control = a.ptr<int64_t>("control_state");
    const uint8_t *failure = a.ptr<uint8_t>("failure"), *alive = a.ptr<uint8_t>("alive"), *query = a.ptr<uint8_t>("query");
    const int64_t* member = a.ptr<int64_t>("member");
    const uint8_t* followed = a.ptr<uint8_t>("followed");
    Scratch& s = reused_scratch(b.m.cfg);
    for (int64_t r = 0; r < b.m.R; ++r) {
      Copy& k = b.copies[r];
      Decision d;
      d.row = row[r], d.rl_choice = rl_choice[r], d.query = query[r] != 0, d.control = control[r];
      d.member = member[r], d.followed = followed[r] != 0;
      update(b.m, L, r, k, d, recorded[r], failure[r] == 0, next_state[r], alive[r] != 0, b.rec + r * b.T * L.size,
             b.irec + r * b.T * IREC, s);
      ++k.t;
    }
  });
}

// ------------------------------------------------------------ the learner alone
// For loops that keep the whole policy in Python (gates or oracles written in
// Python, rollout recording): N = R·C copies step in lock-step.
struct Steps {
  LearnerConfig cfg;
  int64_t R, C, T;
  float *w_in, *w_h, *b, *w_out, *b_out;
  float *h, *c, *rec;  // [N, H], [N, H], [N, T, size]
  int32_t* irec;        // [N, T, 3]
};

Steps steps_of(const Args& a) {
  Steps m;
  m.cfg = learner_config(a);
  m.R = a.i("runs");
  m.C = a.i("copies");
  m.T = a.i("max_steps");
  params_from(a, m.w_in, m.w_h, m.b, m.w_out, m.b_out);
  m.h = a.ptr<float>("h");
  m.c = a.ptr<float>("c");
  m.rec = a.ptr<float>("records", true);
  m.irec = a.ptr<int32_t>("int_records", true);
  return m;
}

// learner_forward(args): step t for every copy. rows [N], sign [N], mask [N, A]
// (uint8), u [N] (the learner stream's draws) -> probs_out, output_out [N, A],
// action_out [N]; recorded at step t when `records` is given.
PyObject* learner_forward(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Steps m = steps_of(a);
    const Layout L(m.cfg.H, m.cfg.A);
    const int64_t t = a.i("t");
    const int64_t* rows = a.ptr<int64_t>("rows");
    const float* sign = a.ptr<float>("sign");
    const uint8_t* mask = a.ptr<uint8_t>("mask");
    const float* u = a.ptr<float>("u");
    float* probs = a.ptr<float>("probs_out");
    float* output = a.ptr<float>("output_out");
    int64_t* action = a.ptr<int64_t>("action_out");
    if (m.rec && t >= m.T) throw std::invalid_argument("fused engine: execution longer than its record buffers");
    const int H = m.cfg.H, A = m.cfg.A;
    for (int64_t n = 0; n < m.R * m.C; ++n) {
      const Params p = params_of(m.w_in, m.w_h, m.b, m.w_out, m.b_out, m.cfg, n / m.C);
      float logits[MAX_ACTIONS];
      float* rt = m.rec ? m.rec + (n * m.T + t) * L.size : nullptr;
      cell_forward(m.cfg, L, p, rows[n], sign[n], m.h + n * H, m.c + n * H, output + n * A, logits, rt);
      if (rt)
        for (int k = 0; k < A; ++k) rt[L.mask + k] = mask[n * A + k] ? 1.0f : 0.0f;
      action[n] = act(output + n * A, mask + n * A, A, u[n], probs + n * A);
    }
  });
}

// learner_learn(args): the SGD step after step t. rows [N] (step t's input
// rows), chosen [N], failure [N] (uint8), active [N] (uint8). Training runs one
// copy per run.
PyObject* learner_learn(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const Steps m = steps_of(a);
    if (!m.rec || !m.irec || m.C != 1) throw std::invalid_argument("fused engine: learning needs records, one copy per run");
    const Layout L(m.cfg.H, m.cfg.A);
    const int64_t t = a.i("t");
    const int64_t* rows = a.ptr<int64_t>("rows");
    const int64_t* chosen = a.ptr<int64_t>("chosen");
    const uint8_t* failure = a.ptr<uint8_t>("failure");
    const uint8_t* active = a.ptr<uint8_t>("active");
    Scratch& s = reused_scratch(m.cfg);
    for (int64_t r = 0; r < m.R; ++r) {
      int32_t* it = m.irec + (r * m.T + t) * IREC;
      it[0] = static_cast<int32_t>(rows[r]), it[1] = static_cast<int32_t>(chosen[r]), it[2] = failure[r] ? 1 : 0;
      const Params p = params_of(m.w_in, m.w_h, m.b, m.w_out, m.b_out, m.cfg, r);
      learn(m.cfg, L, p, m.rec + r * m.T * L.size, m.irec + r * m.T * IREC, static_cast<int>(t), active[r] != 0, s);
    }
  });
}

PyObject* copy_size(PyObject*, PyObject*) { return PyLong_FromSize_t(sizeof(Copy)); }

// agreement_step(args): SharedAutomataEnv._step for N copies. keys [N] and
// counter: the env streams (draws counter+1, counter+2 of each); control_state,
// black_box_state, action [N] -> next_control, next_black_box, recorded [N]
// (int64), success [N] (uint8), reward [N] (float: 1 on success), mask [N, A]
// (uint8: the next control state's enabled actions).
PyObject* agreement_step(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    Agreement g = agreement_of(a);
    const int64_t n = a.i("copies"), A = a.i("num_actions");
    const uint64_t counter = static_cast<uint64_t>(a.i("counter"));
    const uint64_t* keys = a.ptr<uint64_t>("keys");
    const int64_t *control = a.ptr<int64_t>("control_state"), *black_box = a.ptr<int64_t>("black_box_state");
    const int64_t* action = a.ptr<int64_t>("action");
    int64_t *next_control = a.ptr<int64_t>("next_control_out"), *next_black_box = a.ptr<int64_t>("next_black_box_out");
    int64_t* recorded = a.ptr<int64_t>("recorded_out");
    uint8_t* success = a.ptr<uint8_t>("success_out");
    float* reward = a.ptr<float>("reward_out");
    uint8_t* mask = a.ptr<uint8_t>("mask_out");
    for (int64_t i = 0; i < n; ++i) {
      Stream st{keys[i], counter};
      const Transition tr = agreement(g, A, control[i], black_box[i], action[i], st);
      next_control[i] = tr.control, next_black_box[i] = tr.black_box, recorded[i] = tr.recorded;
      success[i] = tr.success;
      reward[i] = tr.success ? 1.0f : 0.0f;
      std::memcpy(mask + i * A, g.control_mask + tr.control * A, A);
    }
  });
}

// ------------------------------------------------------------ the teacher's value iteration
// value_iteration(args): Jacobi sweeps of tsc.oracles._JointMDP.backup on the value
// table value [black_box_state, control_state] (float64, read and written back):
//   best   = max_a value[rows[a][e], cols[a][c]]   (-inf where rows = n_e or cols = n_c)
//   fail   = sum_a value[moved[a][e], c] * own[a][e], a in order 0..A-1, from 0
//   result = max(gamma * best + 1, can_fail[e][c] ? gamma * fail : -inf)
// with torch's operations one by one, each rounded as torch rounds it: torch's
// addcmul_ fuses fail + value * own into one FMA where its CPU kernels have FMA
// (AVX2, AVX512) and not in its default kernels, so Python says which (`fused`, from
// a probe of torch); nothing else is contracted (setup.py builds with
// -ffp-contract=off), and torch.maximum's NaN propagation is kept: the numbers are the
// torch path's, bit for bit (tests/test_oracles.py). A sweep whose largest absolute
// change is below tol ends the iteration and is not kept (the Python loop keeps the
// table before it). At most max_sweeps sweeps, and none begun once `seconds` have
// passed (inf: no limit), so that Python can say how far it is between calls. The
// rows of the table are split into `threads` fixed blocks: each entry is computed
// alone, so the result does not depend on threads. sweeps_out [1] (int64): the sweeps
// done (the last one included when it converged); change_out [1] (float64): the
// largest change of the last sweep.

// torch.maximum: NaN if either is
inline double max_nan(double x, double y) {
  const double larger = x > y ? x : y;  // y where either is NaN
  return x != x ? x : larger;
}

struct JointMDP {
  int64_t n_c = 0, n_e = 0, A = 0;
  const int64_t *rows = nullptr, *moved = nullptr;
  std::vector<int32_t> cols;  // [a, c], as 32-bit indices (half the cache the gathers take)
  const double* own = nullptr;
  const uint8_t* can_fail = nullptr;
  double gamma = 0.9;
};

#if defined(__GNUC__) && defined(__x86_64__)
#define TSC_VALUE_AVX2 1

// The finite kernel's last pass (below) four entries at a time: the same operations
// (maxpd is the select x > y ? x : y). NaN if an entry is (a sum that overflowed).
__attribute__((target("avx2"))) inline double finish_avx2(double* best, const double* sum, const uint8_t* ok,
                                                          const double* old, int64_t n, double gamma) {
  const __m256d g = _mm256_set1_pd(gamma), one = _mm256_set1_pd(1.0), sign = _mm256_set1_pd(-0.0);
  const __m256d minus_inf = _mm256_set1_pd(-std::numeric_limits<double>::infinity());
  __m256d largest = _mm256_setzero_pd(), nan = _mm256_setzero_pd();
  int64_t c = 0;
  for (; c + 4 <= n; c += 4) {
    const __m256d success = _mm256_add_pd(_mm256_mul_pd(_mm256_loadu_pd(best + c), g), one);
    const __m256d kept = _mm256_mul_pd(_mm256_loadu_pd(sum + c), g);
    int32_t four;
    std::memcpy(&four, ok + c, sizeof four);
    const __m256i flags = _mm256_cvtepu8_epi64(_mm_cvtsi32_si128(four));
    const __m256d can = _mm256_castsi256_pd(_mm256_cmpgt_epi64(flags, _mm256_setzero_si256()));
    const __m256d failure = _mm256_blendv_pd(minus_inf, kept, can);
    const __m256d v = _mm256_max_pd(success, failure);
    _mm256_storeu_pd(best + c, v);
    nan = _mm256_or_pd(nan, _mm256_cmp_pd(v, v, _CMP_UNORD_Q));
    const __m256d d = _mm256_andnot_pd(sign, _mm256_sub_pd(v, _mm256_loadu_pd(old + c)));
    largest = _mm256_max_pd(d, largest);
  }
  double lanes[4];
  _mm256_storeu_pd(lanes, largest);
  double change = 0.0;
  for (double x : lanes) change = x > change ? x : change;
  bool any_nan = _mm256_movemask_pd(nan) != 0;
  for (; c < n; ++c) {
    const double scaled = best[c] * gamma;
    const double success = scaled + 1.0;
    const double failure = ok[c] ? sum[c] * gamma : -std::numeric_limits<double>::infinity();
    const double v = success > failure ? success : failure;
    best[c] = v;
    any_nan = any_nan || v != v;
    const double d = std::fabs(v - old[c]);
    change = d > change ? d : change;
  }
  return any_nan ? std::numeric_limits<double>::quiet_NaN() : change;
}
#else
#define TSC_VALUE_AVX2 0
#endif


// Rows [e0, e1) of `next` from `value` (both padded: n_c + 1 columns, the last -inf);
// returns their largest absolute change (NaN if any is). Per action, the failure's row
// is read first, in order: it is the row the success gathers from, now in cache.
// FINITE: every entry of `value` is finite, and the black box's own choice never takes
// an action it cannot: then nothing is NaN (plain maxima, with no branch the data
// decides), and those actions add nothing (value * 0 leaves a sum that is never -0
// as it is; their successes are -inf). AVX2: the last pass of a finite table four
// entries at a time. (The gathers stay scalar: AVX2's vgatherdpd took twice as long
// on the 2-core Xeon of docs/performance.md.)
template <bool FUSED, bool FINITE, bool AVX2>
TSC_ALWAYS_INLINE double sweep_rows(const JointMDP& m, const double* value, double* next, int64_t e0, int64_t e1,
                                    double* fail) {
  const int64_t n_c = m.n_c, n_e = m.n_e, w = n_c + 1;
  const double inf = std::numeric_limits<double>::infinity(), gamma = m.gamma;
  double change = 0.0;
  bool nan = false;
  for (int64_t e = e0; e < e1; ++e) {
    double* __restrict best = next + e * w;
    double* __restrict sum = fail;
    std::fill(best, best + n_c, -inf);
    std::fill(sum, sum + n_c, 0.0);
    for (int64_t a = 0; a < m.A; ++a) {
      const int64_t r = m.rows[a * n_e + e];
      if (FINITE && r == n_e) continue;
      const double* __restrict stay = value + m.moved[a * n_e + e] * w;
      const double p = m.own[a * n_e + e];
      for (int64_t c = 0; c < n_c; ++c) {
        if constexpr (FUSED) {
          sum[c] = std::fma(stay[c], p, sum[c]);
        } else {
          const double term = stay[c] * p;
          sum[c] = sum[c] + term;
        }
      }
      if (r == n_e) continue;  // the black box cannot take a here: every pair's next value is -inf
      const double* __restrict row = value + r * w;
      const int32_t* __restrict col = m.cols.data() + a * n_c;
      for (int64_t c = 0; c < n_c; ++c) {
        const double x = row[col[c]];
        best[c] = FINITE ? (x > best[c] ? x : best[c]) : max_nan(best[c], x);
      }
    }
    const uint8_t* __restrict ok = m.can_fail + e * n_c;
    const double* __restrict old = value + e * w;
#if TSC_VALUE_AVX2
    if constexpr (FINITE && AVX2) {
      const double d = finish_avx2(best, sum, ok, old, n_c, gamma);
      change = d > change ? d : change;
      nan = nan || d != d;
      continue;
    }
#endif
    for (int64_t c = 0; c < n_c; ++c) {
      const double scaled = best[c] * gamma;
      const double success = scaled + 1.0;
      const double failure = ok[c] ? sum[c] * gamma : -inf;
      const double v = FINITE ? (success > failure ? success : failure) : max_nan(success, failure);
      best[c] = v;
      const double d = std::fabs(v - old[c]);
      change = d > change ? d : change;
      nan = nan || d != d;
    }
  }
  return nan ? std::numeric_limits<double>::quiet_NaN() : change;
}

using SweepRows = double (*)(const JointMDP&, const double*, double*, int64_t, int64_t, double*);
template <bool FUSED, bool FINITE>
double sweep_generic(const JointMDP& m, const double* v, double* n, int64_t e0, int64_t e1, double* f) {
  return sweep_rows<FUSED, FINITE, false>(m, v, n, e0, e1, f);  // std::fma: libm's where the target has no FMA
}
#if TSC_VALUE_AVX2
// the same for AVX2, std::fma one instruction (and nothing contracted: -ffp-contract=off)
template <bool FINITE>
__attribute__((target("avx2"))) double sweep_plain_avx2(const JointMDP& m, const double* v, double* n, int64_t e0,
                                                        int64_t e1, double* f) {
  return sweep_rows<false, FINITE, true>(m, v, n, e0, e1, f);
}
template <bool FINITE>
__attribute__((target("avx2,fma"))) double sweep_fused_avx2(const JointMDP& m, const double* v, double* n, int64_t e0,
                                                            int64_t e1, double* f) {
  return sweep_rows<true, FINITE, true>(m, v, n, e0, e1, f);
}
#endif

SweepRows sweep_for(bool fused, bool finite) {
#if TSC_VALUE_AVX2
  if (__builtin_cpu_supports("avx2")) {
    if (!fused) return finite ? sweep_plain_avx2<true> : sweep_plain_avx2<false>;
    if (__builtin_cpu_supports("fma")) return finite ? sweep_fused_avx2<true> : sweep_fused_avx2<false>;
  }
#endif
  if (fused) return finite ? sweep_generic<true, true> : sweep_generic<true, false>;
  return finite ? sweep_generic<false, true> : sweep_generic<false, false>;
}

PyObject* value_iteration(PyObject*, PyObject* args) {
  PyObject* d = nullptr;
  if (!PyArg_ParseTuple(args, "O!", &PyDict_Type, &d)) return nullptr;
  int64_t done = 0;
  double change = 0.0;
  try {
    const Args a{d};
    JointMDP m;
    m.n_c = a.i("control_states");
    m.n_e = a.i("black_box_states");
    m.A = a.i("num_actions");
    m.rows = a.ptr<int64_t>("rows");
    const int64_t* cols = a.ptr<int64_t>("cols");
    m.moved = a.ptr<int64_t>("moved");
    m.own = a.ptr<double>("own");
    m.can_fail = a.ptr<uint8_t>("can_fail");
    m.gamma = a.d("gamma");
    const bool fused = a.i("fused") != 0;
    const double tol = a.d("tol"), seconds = a.d("seconds");
    const int64_t max_sweeps = a.i("max_sweeps");
    int threads = static_cast<int>(a.i("threads"));
    double* value = a.ptr<double>("value");
    int64_t* sweeps_out = a.ptr<int64_t>("sweeps_out");
    double* change_out = a.ptr<double>("change_out");
    if (m.n_c < 1 || m.n_e < 1 || m.A < 1) throw std::invalid_argument("value iteration: empty automata");
    bool own_zero = true;  // a black box's own choice never takes an action it cannot (FINITE skips those)
    for (int64_t i = 0; i < m.A * m.n_e; ++i) {
      if (m.rows[i] < 0 || m.rows[i] > m.n_e || m.moved[i] < 0 || m.moved[i] >= m.n_e)
        throw std::invalid_argument("value iteration: a black-box move out of range");
      own_zero = own_zero && (m.rows[i] < m.n_e || m.own[i] == 0.0);
    }
    if (m.n_c >= INT32_MAX) throw std::invalid_argument("value iteration: too many control states");
    m.cols.resize(static_cast<size_t>(m.A * m.n_c));
    for (int64_t i = 0; i < m.A * m.n_c; ++i) {
      if (cols[i] < 0 || cols[i] > m.n_c) throw std::invalid_argument("value iteration: a control move out of range");
      m.cols[i] = static_cast<int32_t>(cols[i]);
    }
    // a thread per 2^18 entries at least (a few milliseconds a sweep): threads are started every sweep
    threads = static_cast<int>(std::max<int64_t>(1, std::min<int64_t>({threads, m.n_e, m.n_e * m.n_c >> 18})));
    const int64_t w = m.n_c + 1;
    std::vector<double> first(static_cast<size_t>(m.n_e * w)), second(first.size());
    for (int64_t e = 0; e < m.n_e; ++e) {
      std::copy(value + e * m.n_c, value + (e + 1) * m.n_c, first.data() + e * w);
      first[e * w + m.n_c] = second[e * w + m.n_c] = -std::numeric_limits<double>::infinity();
    }
    double *cur = first.data(), *nxt = second.data();
    std::vector<std::vector<double>> fails(threads, std::vector<double>(m.n_c));
    std::vector<double> changes(threads);
    const auto start = std::chrono::steady_clock::now();
    std::string failed;  // an exception may not leave the block that released the GIL
    Py_BEGIN_ALLOW_THREADS
    try {
      // the table is finite where the sweep before changed by a finite amount (then both were)
      bool finite = own_zero && std::all_of(value, value + m.n_e * m.n_c, [](double x) { return std::isfinite(x); });
      while (done < max_sweeps) {
        const SweepRows sweep = sweep_for(fused, finite);
        if (threads == 1) {
          changes[0] = sweep(m, cur, nxt, 0, m.n_e, fails[0].data());
        } else {
          std::vector<std::thread> pool;
          try {
            for (int t = 0; t < threads; ++t)
              pool.emplace_back([&, t] {
                changes[t] = sweep(m, cur, nxt, m.n_e * t / threads, m.n_e * (t + 1) / threads, fails[t].data());
              });
          } catch (...) {
            for (auto& th : pool) th.join();
            throw;
          }
          for (auto& th : pool) th.join();
        }
        change = 0.0;
        for (double x : changes) change = max_nan(change, x);
        ++done;
        finite = own_zero && std::isfinite(change);
        if (change < tol) break;  // not kept
        std::swap(cur, nxt);
        if (std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() >= seconds) break;
      }
    } catch (const std::exception& err) {
      failed = err.what();
    }
    Py_END_ALLOW_THREADS
    if (!failed.empty()) throw std::runtime_error("value iteration: " + failed);
    for (int64_t e = 0; e < m.n_e; ++e) std::copy(cur + e * w, cur + e * w + m.n_c, value + e * m.n_c);
    sweeps_out[0] = done;
    change_out[0] = change;
  } catch (const std::exception& err) {
    if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, err.what());
    return nullptr;
  }
  Py_RETURN_NONE;
}

// The constants this module was built with (tsc.native checks them against tsc.core).
PyObject* constants(PyObject*, PyObject*) {
  PyObject* d = PyDict_New();
  if (!d) return nullptr;
  const std::pair<const char*, long> items[] = {
      {"ABI_VERSION", ABI_VERSION}, {"MAX_MEMBERS", MAX_MEMBERS}, {"MAX_HORIZON", MAX_HORIZON},
      {"MAX_ACTIONS", MAX_ACTIONS}, {"MAX_HIDDEN", MAX_HIDDEN}};
  for (const auto& [name, value] : items) {
    PyObject* v = PyLong_FromLong(value);
    if (!v || PyDict_SetItemString(d, name, v) < 0) {
      Py_XDECREF(v);
      Py_DECREF(d);
      return nullptr;
    }
    Py_DECREF(v);
  }
  return d;
}

// A field's type as claims() exports it: "float", "int", "bool", or its choices' list.
PyObject* field_type(const char* type) {
  const std::string t(type);
  if (t.rfind("choice:", 0) != 0) return PyUnicode_FromString(type);
  PyObject* choices = PyList_New(0);
  std::string rest = t.substr(7);
  for (size_t start = 0; choices;) {
    const size_t end = rest.find('|', start);
    PyObject* c = PyUnicode_FromString(rest.substr(start, end == std::string::npos ? end : end - start).c_str());
    if (!c || PyList_Append(choices, c) < 0) Py_CLEAR(choices);
    Py_XDECREF(c);
    if (end == std::string::npos) break;
    start = end + 1;
  }
  return choices;
}

// {name: {"id", "version", "fields": {field: type}}} of one claims table.
PyObject* claims_of(const Claim* table, int count, const FieldDecl* fields) {
  PyObject* out = PyDict_New();
  for (int id = 0; out && id < count; ++id) {
    PyObject* names = PyDict_New();
    for (int f : table[id].fields) {
      PyObject* type = names ? field_type(fields[f].type) : nullptr;
      if (!type || PyDict_SetItemString(names, fields[f].name, type) < 0) Py_CLEAR(names);
      Py_XDECREF(type);
    }
    PyObject* claim = names ? Py_BuildValue("{s:i,s:i,s:O}", "id", id, "version", table[id].version, "fields", names)
                            : nullptr;
    Py_XDECREF(names);
    if (!claim || PyDict_SetItemString(out, table[id].name, claim) < 0) Py_CLEAR(out);
    Py_XDECREF(claim);
  }
  return out;
}

// What this module implements: its gates, oracles and streams (tsc.native.claims).
PyObject* claims(PyObject*, PyObject*) {
  PyObject* gates = claims_of(GATES, NUM_GATES, GATE_FIELDS);
  PyObject* oracles = claims_of(ORACLES, NUM_ORACLES, ORACLE_FIELDS);
  PyObject* streams = PyList_New(NUM_STREAMS);
  for (int k = 0; streams && k < NUM_STREAMS; ++k) PyList_SET_ITEM(streams, k, PyUnicode_FromString(STREAM_NAMES[k]));
  PyObject* out = gates && oracles && streams
                      ? Py_BuildValue("{s:O,s:O,s:O}", "gates", gates, "oracles", oracles, "streams", streams)
                      : nullptr;
  Py_XDECREF(gates);
  Py_XDECREF(oracles);
  Py_XDECREF(streams);
  return out;
}

// The hash of the fused.cpp this module was built from (setup.py): a test tells a stale build.
PyObject* source_hash(PyObject*, PyObject*) { return PyUnicode_FromString(TSC_SOURCE_HASH); }

PyObject* record_size(PyObject*, PyObject* args) {
  int H = 0, A = 0;
  if (!PyArg_ParseTuple(args, "ii", &H, &A)) return nullptr;
  return PyLong_FromLong(Layout(H, A).size);
}

// derive_keys(seed, stream_id, copy), for the tests
PyObject* derive(PyObject*, PyObject* args) {
  long long seed = 0, sid = 0, copy = 0;
  if (!PyArg_ParseTuple(args, "LLL", &seed, &sid, &copy)) return nullptr;
  return PyLong_FromLongLong(static_cast<long long>(derive_key(seed, sid, copy)));
}

// tanh(args): out[n] = the learner's tanh of values[n] (float32), with the baseline
// kernels (avx2 = 0) or the AVX2 ones (avx2 = 1, where the CPU has AVX2).
void tanh_baseline(const float* in, float* out, int n) { tanh_span(in, out, n); }
TSC_TARGET_AVX2 void tanh_avx2(const float* in, float* out, int n) { tanh_span(in, out, n); }

PyObject* tanh_values(PyObject*, PyObject* args) {
  return guarded(args, [](const Args& a) {
    const float* in = a.ptr<float>("values");
    float* out = a.ptr<float>("out");
    const int64_t n = a.i("n");
    const bool avx2 = a.i("avx2") != 0;
    if (avx2 && !(TSC_KERNELS_AVX2 && avx2_cpu())) throw std::invalid_argument("fused engine: no AVX2 kernels here");
    float x[8] = {}, y[8];
    for (int64_t k = 0; k < n; k += 8) {  // 8 at a time, padded, as the learner calls it
      const int m = static_cast<int>(std::min<int64_t>(8, n - k));
      std::copy(in + k, in + k + m, x);
      std::fill(x + m, x + 8, 0.0f);
      (avx2 ? tanh_avx2 : tanh_baseline)(x, y, m);
      std::copy(y, y + m, out + k);
    }
  });
}

// kernels(): which learner kernels run here ("avx2" or "baseline").
PyObject* kernels(PyObject*, PyObject*) { return PyUnicode_FromString(avx2_kernels() ? "avx2" : "baseline"); }

PyMethodDef methods[] = {
    {"train_executions", train_executions, METH_VARARGS, "Train every run of a batch through some executions."},
    {"test_executions", test_executions, METH_VARARGS, "Test every run of a batch."},
    {"copies_begin", copies_begin, METH_VARARGS, "A new execution of every copy of a Python-stepped env."},
    {"policy_step", policy_step, METH_VARARGS, "Learner, oracle, gate and action for every copy."},
    {"copies_end", copies_end, METH_VARARGS, "The end of an execution of every copy (training)."},
    {"update_step", update_step, METH_VARARGS, "Learner and Q-table updates for every run."},
    {"copy_size", copy_size, METH_NOARGS, "Bytes of one copy's state."},
    {"agreement_step", agreement_step, METH_VARARGS, "One agreement-protocol step of N copies."},
    {"learner_forward", learner_forward, METH_VARARGS, "One learner step for every copy."},
    {"learner_learn", learner_learn, METH_VARARGS, "One SGD step for every run."},
    {"constants", constants, METH_NOARGS, "The constants (tsc/core.py's) this module was built with."},
    {"claims", claims, METH_NOARGS, "The gates, oracles, per-run fields and streams this module implements."},
    {"source_hash", source_hash, METH_NOARGS, "The hash of the fused.cpp this module was built from."},
    {"record_size", record_size, METH_VARARGS, "Floats a training step records, for (hidden_size, num_actions)."},
    {"derive_key", derive, METH_VARARGS, "rng.derive_keys(seed, stream_id, copy) as an int64."},
    {"value_iteration", value_iteration, METH_VARARGS, "Sweeps of the teacher's value iteration (tsc.oracles)."},
    {"tanh", tanh_values, METH_VARARGS, "The learner's tanh of float32 values, with either kernel set."},
    {"kernels", kernels, METH_NOARGS, "Which learner kernels run here: 'avx2' or 'baseline'."},
    {nullptr, nullptr, 0, nullptr},
};

PyModuleDef module = {PyModuleDef_HEAD_INIT, "tsc._fused", "The fused engine (tsc/csrc/fused.cpp).", -1, methods,
                      nullptr, nullptr, nullptr, nullptr};

}  // namespace

PyMODINIT_FUNC PyInit__fused(void) {
  return PyModule_Create(&module);
}
