// PfRandom: the particle filter's per-instance random number generator. Fully specified so
// that a seed gives bit-identical particle sets on every platform and standard library
// (std::normal_distribution is implementation-defined, so it is not used):
//   - engine: xoshiro256++ (Blackman & Vigna), state seeded from a 64-bit seed by SplitMix64;
//   - Uniform(): top 53 bits of one draw, in [0, 1);
//   - Normal(): 128-layer Ziggurat (Marsaglia & Tsang 2000, in Doornik's 2005 double form);
//     the fast path (~99% of draws) uses one engine draw and one multiply; its tables are
//     built once with exp/log/sqrt (correctly rounded sqrt; glibc's exp/log are the only
//     libm dependence, as in the motion model's sin/cos).
// The engine state (four u64) is the whole state: Normal() keeps nothing between calls (no
// cached second variate), so state() / SetState() save and restore the stream exactly.
//
// Thread safety: a PfRandom is not thread-safe; the tables are immutable and shared.
#pragma once

#include <array>
#include <cstdint>

namespace locd {

class PfRandom {
 public:
  using State = std::array<uint64_t, 4>;

  explicit PfRandom(uint64_t seed);

  // The engine state; SetState(state()) continues the same stream. SetState returns false
  // and changes nothing for the all-zero state (xoshiro's only fixed point, never reached
  // from a seed).
  State state() const { return {s_[0], s_[1], s_[2], s_[3]}; }
  bool SetState(const State& s) {
    if ((s[0] | s[1] | s[2] | s[3]) == 0) return false;
    for (int i = 0; i < 4; ++i) s_[i] = s[i];
    return true;
  }

  uint64_t Next() {
    const uint64_t result = Rotl(s_[0] + s_[3], 23) + s_[0];
    const uint64_t t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = Rotl(s_[3], 45);
    return result;
  }
  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  // Uniform in (0, 1).
  double UniformOpen() { return (static_cast<double>(Next() >> 12) + 0.5) * 0x1.0p-52; }
  // Standard normal N(0, 1) (Ziggurat).
  double Normal();

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  double NormalSlow(int i, double u);

  uint64_t s_[4];
};

}  // namespace locd
