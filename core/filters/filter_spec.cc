#include "core/filters/filter_spec.h"

#include <charconv>
#include <cmath>

namespace locd {

std::vector<std::string> KnownFilterKinds() {
  return {"odometry", "cekf", "cekf_ht", "cekf_pass", "cekf_mh", "qekf", "pf", "ekf_wifi", "ekf_wifi_mh", "ekf_wifi_bias", "pf_wifi"};
}

bool IsKnownFilterKind(std::string_view kind) {
  for (const std::string& k : KnownFilterKinds())
    if (k == kind) return true;
  return false;
}

Status CheckFilterKind(std::string_view kind) {
  if (IsKnownFilterKind(kind)) return Status::Ok();
  std::string list;
  for (const std::string& k : KnownFilterKinds()) list += (list.empty() ? "" : ", ") + k;
  return Status::InvalidArgument("unknown kind '" + std::string(kind) + "' (known: " + list + ")");
}

Status CheckParticleCount(int64_t n) {
  if (n < 1 || n > kMaxParticles)
    return Status::InvalidArgument("particle count must be an integer in [1, " + std::to_string(kMaxParticles) + "]");
  return Status::Ok();
}

StatusOr<FilterSpec> ParseFilterSpec(std::string_view spec) {
  const std::string what = "filter '" + std::string(spec) + "'";
  const size_t colon = spec.find(':');
  const std::string_view kind = spec.substr(0, colon);
  LOCD_RETURN_IF_ERROR(CheckFilterKind(kind).WithPrefix(what));
  FilterSpec out;
  out.kind = std::string(kind);
  if (colon == std::string_view::npos) return out;
  const std::string_view arg = spec.substr(colon + 1);
  // A decimal integer, or 0 (out of every range below) if `a` is not one.
  auto integer = [](std::string_view a) {
    int64_t n = 0;
    const auto [p, ec] = std::from_chars(a.data(), a.data() + a.size(), n);
    return ec != std::errc() || p != a.data() + a.size() ? int64_t{0} : n;
  };
  constexpr std::string_view kMissReads = "miss_reads=";
  if (kind == "pf") {
    const int64_t n = integer(arg);
    LOCD_RETURN_IF_ERROR(CheckParticleCount(n).WithPrefix(what));
    out.particles = static_cast<int>(n);
  } else if ((kind == "cekf" || kind == "cekf_ht" || kind == "cekf_pass" || kind == "cekf_mh") && arg.substr(0, kMissReads.size()) == kMissReads) {
    const int64_t n = integer(arg.substr(kMissReads.size()));
    if (n < 1 || n > kMaxMissReads)
      return Status::InvalidArgument(what + ": miss_reads must be an integer in [1, " + std::to_string(kMaxMissReads) +
                                     "]");
    out.miss_reads = static_cast<int>(n);
  } else if (kind == "ekf_wifi" || kind == "ekf_wifi_mh" || kind == "ekf_wifi_bias" || kind == "pf_wifi") {
    // One or more options separated by ':': constrained | unconstrained | gate=X.
    constexpr std::string_view kGate = "gate=";
    std::string_view rest = arg;
    while (true) {
      const size_t next = rest.find(':');
      const std::string_view opt = rest.substr(0, next);
      if (opt == "unconstrained" || opt == "constrained") {
        out.speed_constraint = opt == "constrained";
      } else if (opt == "radio_map" && (kind == "ekf_wifi_bias" || kind == "pf_wifi")) {
        out.wifi_use_radio_map = true;
      } else if (kind == "pf_wifi" && !opt.empty() && opt.find_first_not_of("0123456789") == std::string_view::npos) {
        const int64_t n = integer(opt);
        LOCD_RETURN_IF_ERROR(CheckParticleCount(n).WithPrefix(what));
        out.particles = static_cast<int>(n);
      } else if (kind != "pf_wifi" && opt.substr(0, kGate.size()) == kGate) {
        const std::string_view num = opt.substr(kGate.size());
        double g = -1;
        const auto [p, ec] = std::from_chars(num.data(), num.data() + num.size(), g);
        if (ec != std::errc() || p != num.data() + num.size() || !std::isfinite(g) || g < 0)
          return Status::InvalidArgument(what + ": gate must be a number >= 0 (0: off)");
        out.wifi_gate_chi2 = g;
      } else {
        return Status::InvalidArgument(what + ": '" + std::string(kind) + "' takes no option '" + std::string(opt) + "'");
      }
      if (next == std::string_view::npos) break;
      rest = rest.substr(next + 1);
    }
  } else {
    return Status::InvalidArgument(what + ": '" + std::string(kind) + "' takes no option '" + std::string(arg) + "'");
  }
  return out;
}

Status ParseFilterSpec(std::string_view spec, FilterConfig* out) {
  LOCD_ASSIGN_OR_RETURN(FilterSpec s, ParseFilterSpec(spec));
  out->kind = s.kind;
  if (s.particles) out->particles = *s.particles;
  if (s.speed_constraint) out->speed_constraint = *s.speed_constraint;
  if (s.miss_reads) out->miss_reads = *s.miss_reads;
  if (s.wifi_gate_chi2) out->wifi_gate_chi2 = *s.wifi_gate_chi2;
  if (s.wifi_use_radio_map) out->wifi_use_radio_map = *s.wifi_use_radio_map;
  return Status::Ok();
}

Status ValidateWifiFilterConfig(const FilterConfig& f) {
  if (f.wifi_gate_chi2 && (!std::isfinite(*f.wifi_gate_chi2) || *f.wifi_gate_chi2 < 0))
    return Status::InvalidArgument("filter.wifi_gate_chi2: must be finite and >= 0, got " +
                                   std::to_string(*f.wifi_gate_chi2));
  if (!std::isfinite(f.wifi_bias_fraction) || f.wifi_bias_fraction < 0 || f.wifi_bias_fraction >= 1)
    return Status::InvalidArgument("filter.wifi_bias_fraction: must be in [0, 1), got " +
                                   std::to_string(f.wifi_bias_fraction));
  if (!std::isfinite(f.wifi_bias_corr_m) || !(f.wifi_bias_corr_m > 0))
    return Status::InvalidArgument("filter.wifi_bias_corr_m: must be finite and > 0, got " +
                                   std::to_string(f.wifi_bias_corr_m));
  if (std::isnan(f.wifi_bias_tau_s) || !(f.wifi_bias_tau_s > 0))
    return Status::InvalidArgument("filter.wifi_bias_tau_s: must be > 0 (inf: static), got " +
                                   std::to_string(f.wifi_bias_tau_s));
  return Status::Ok();
}

}  // namespace locd
