// Filter specs as written on command lines and in `locctl apply` files: "cekf", "pf:1000",
// "ekf_wifi", "ekf_wifi:unconstrained". One parser for locsim, locctl (apply, simulate) and the
// benchmarks; it needs no estimator code, so it lives in locd_core.
//
// Syntax: KIND[:OPTION] where KIND is one of KnownFilterKinds() and OPTION is
//   - for "pf": the particle count, a decimal integer in [1, kMaxParticles];
//   - for "ekf_wifi", "ekf_wifi_mh" and "ekf_wifi_bias": one or more of "constrained" or
//     "unconstrained" (the storage-area speed constraint) and "gate=X" (the χ² innovation
//     gate FilterConfig::wifi_gate_chi2, X >= 0, 0 = off), separated by ':', e.g.
//     "ekf_wifi_bias:unconstrained:gate=9"; "ekf_wifi_bias" also takes "radio_map"
//     (FilterConfig::wifi_use_radio_map);
//   - for "pf_wifi": one or more of the particle count N, "constrained" / "unconstrained" and
//     "radio_map", separated by ':', e.g. "pf_wifi:2000:radio_map" (no gate: its outlier
//     model is in the likelihood);
//   - for "cekf", "cekf_ht", "cekf_pass" and "cekf_mh": "miss_reads=N", N a decimal integer in [1, kMaxMissReads]
//     (FilterConfig::miss_reads);
// no other kind takes an option. Case-sensitive, no white space.
//
// Thread safety: free functions over values.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "core/common/status.h"
#include "core/filters/device_config.h"

namespace locd {

// Filter kinds MakeEstimator (core/filters/factory.h) builds, e.g. {"odometry", "cekf", "qekf",
// "pf", "ekf_wifi", ...}.
std::vector<std::string> KnownFilterKinds();
// Returns true iff `kind` is one of KnownFilterKinds().
bool IsKnownFilterKind(std::string_view kind);
// INVALID_ARGUMENT "unknown kind 'kalman' (known: odometry, cekf, ...)" unless IsKnownFilterKind.
Status CheckFilterKind(std::string_view kind);

// True for the kinds whose cost grows with FilterConfig::particles ("pf", "pf_wifi"): the
// tenant quota max_particles applies to them.
inline bool UsesParticles(std::string_view kind) { return kind == "pf" || kind == "pf_wifi"; }

// Largest particle count a filter spec or an apply file may ask for.
inline constexpr int kMaxParticles = 1'000'000;

// INVALID_ARGUMENT "particle count must be an integer in [1, 1000000]" unless
// 1 <= n <= kMaxParticles.
Status CheckParticleCount(int64_t n);

// What a spec says: the kind, and the options it sets (absent = not given).
struct FilterSpec {
  std::string kind;
  std::optional<int> particles;          // "pf:N", "pf_wifi:N"
  std::optional<bool> speed_constraint;  // "ekf_wifi:constrained" / ":unconstrained"
  std::optional<int> miss_reads;         // "cekf:miss_reads=3"
  std::optional<double> wifi_gate_chi2;  // "ekf_wifi:gate=10.83"
  std::optional<bool> wifi_use_radio_map;  // "ekf_wifi_bias:radio_map"
};

// Parses a spec. INVALID_ARGUMENT naming the spec, e.g.
//   "filter 'kalman': unknown kind 'kalman' (known: odometry, cekf, ...)",
//   "filter 'pf:12x': particle count must be an integer in [1, 1000000]",
//   "filter 'cekf:3': 'cekf' takes no option '3'".
StatusOr<FilterSpec> ParseFilterSpec(std::string_view spec);

// Parses `spec` and sets kind (and particles / speed_constraint / miss_reads where the spec
// gives them) of
// `out`; other fields (seed) are kept. On error `out` is unchanged.
Status ParseFilterSpec(std::string_view spec, FilterConfig* out);

}  // namespace locd
