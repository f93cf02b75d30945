#include "clients/locctl/progress.h"

#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <iostream>

namespace locd::locctl {

Progress::Mode Progress::ModeFor(bool json, bool force) {
  const bool tty = isatty(STDERR_FILENO) != 0;
  if (tty && (!json || force)) return Mode::kTerminal;
  if (force) return Mode::kLines;
  return Mode::kOff;
}

Progress::Progress(Mode mode, std::string label, std::string unit)
    : mode_(mode), label_(std::move(label)), unit_(std::move(unit)) {}

std::string Progress::Human(double v) {
  char buf[32];
  if (!std::isfinite(v)) return "-";
  const double a = std::fabs(v);
  if (a < 10000) std::snprintf(buf, sizeof buf, "%.0f", v);
  else if (a < 1e6) std::snprintf(buf, sizeof buf, "%.1fk", v / 1e3);
  else if (a < 1e9) std::snprintf(buf, sizeof buf, "%.2fM", v / 1e6);
  else std::snprintf(buf, sizeof buf, "%.2fG", v / 1e9);
  return buf;
}

std::string Progress::Format(const std::string& label, const std::string& unit, double fraction, uint64_t done,
                             double rate_per_s, double eta_s, const std::string& tail) {
  std::string s = label;
  char buf[64];
  if (fraction >= 0) {
    const double f = std::min(1.0, fraction);
    constexpr int kWidth = 20;
    const int full = static_cast<int>(f * kWidth);
    s += " [";
    for (int i = 0; i < kWidth; ++i) s += i < full ? '#' : (i == full ? '>' : '-');
    if (full >= kWidth) s.back() = '#';
    std::snprintf(buf, sizeof buf, "] %3d%%", static_cast<int>(f * 100));
    s += buf;
  }
  s += "  " + Human(static_cast<double>(done)) + " " + unit;
  if (rate_per_s >= 0) s += "  " + Human(rate_per_s) + " " + unit + "/s";
  if (eta_s >= 0 && std::isfinite(eta_s)) {
    const long e = std::lround(eta_s);
    if (e >= 3600) std::snprintf(buf, sizeof buf, "  ETA %ld:%02ld:%02ld", e / 3600, (e / 60) % 60, e % 60);
    else std::snprintf(buf, sizeof buf, "  ETA %ld:%02ld", e / 60, e % 60);
    s += buf;
  }
  if (!tail.empty()) s += "  " + tail;
  return s;
}

void Progress::Update(double fraction, uint64_t done, const std::string& tail) { Draw(fraction, done, tail, false); }

void Progress::Finish(double fraction, uint64_t done, const std::string& tail) { Draw(fraction, done, tail, true); }

void Progress::Draw(double fraction, uint64_t done, const std::string& tail, bool final) {
  if (mode_ == Mode::kOff) return;
  const auto now = Clock::now();
  window_.push_back({now, done, fraction});
  while (window_.size() > 2 && now - window_.front().t > std::chrono::seconds(3)) window_.pop_front();
  const auto min_gap = mode_ == Mode::kTerminal ? std::chrono::milliseconds(200) : std::chrono::milliseconds(1000);
  if (!final && now - last_draw_ < min_gap) return;
  last_draw_ = now;
  // Rate and ETA over the window (from the start while the window is young).
  const Sample& first = window_.size() > 1 ? window_.front() : Sample{start_, 0, 0.0};
  const double dt = std::chrono::duration<double>(now - first.t).count();
  double rate = -1, eta = -1;
  if (dt > 0.05) {
    rate = static_cast<double>(done - std::min(done, first.done)) / dt;
    if (fraction >= 0 && !final) {
      const double df = fraction - first.fraction;
      if (df > 0) eta = (1.0 - fraction) / (df / dt);
    }
  }
  if (final) {
    // The final line reports the mean over the whole run.
    const double total = std::chrono::duration<double>(now - start_).count();
    rate = total > 0 ? static_cast<double>(done) / total : -1;
  }
  std::string line = Format(label_, unit_, fraction, done, rate, eta, tail);
  if (mode_ == Mode::kTerminal) {
    std::string pad = line.size() < last_len_ ? std::string(last_len_ - line.size(), ' ') : "";
    last_len_ = line.size();
    std::cerr << "\r" << line << pad << (final ? "\n" : "") << std::flush;
  } else {
    std::cerr << line << "\n" << std::flush;
  }
}

}  // namespace locd::locctl
