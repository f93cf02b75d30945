// Progress: the live progress line of long-running locctl verbs (replay, simulate) on stderr:
// a bar when the fraction of the work is known, the count done, the rate over the last few
// seconds, the ETA, and a verb-specific tail (acknowledged events, lag, ...).
//
//   replay [##########>---------]  52%  1.31M events  412k ev/s  ETA 0:03  acked 1.29M
//
// On a terminal the line is redrawn in place (at most 5 times per second); with --progress on a
// stream that is not a terminal (a log file, a CI job) it prints one plain line per second, so
// the progress is visible there too. Off with --json unless forced, and by default when stderr
// is not a terminal. stdout (the verb's result) is never touched.
//
// Thread safety: one thread calls Update/Finish.
#pragma once

#include <chrono>
#include <cstdint>
#include <deque>
#include <string>
#include <utility>

namespace locd::locctl {

class Progress {
 public:
  enum class Mode { kOff, kTerminal, kLines };
  // kTerminal if stderr is a terminal and the output is not JSON; with `force`, kLines when
  // stderr is not a terminal; kOff otherwise.
  static Mode ModeFor(bool json, bool force);

  Progress(Mode mode, std::string label, std::string unit);

  // fraction: share of the work done in [0, 1], or negative if unknown (then no bar, no ETA);
  // done: units done so far; tail: shown after the rate and ETA. Rate-limited: redraws at most
  // every 200 ms (terminal) or 1 s (lines).
  void Update(double fraction, uint64_t done, const std::string& tail = "");
  // Draws the last state and ends the line (the terminal line is kept, not erased).
  void Finish(double fraction, uint64_t done, const std::string& tail = "");

  // The line for a state (without \r or newline). Exposed for tests.
  static std::string Format(const std::string& label, const std::string& unit, double fraction, uint64_t done,
                            double rate_per_s, double eta_s, const std::string& tail);
  // 1234 -> "1234", 12345 -> "12.3k", 1234567 -> "1.23M".
  static std::string Human(double v);

 private:
  void Draw(double fraction, uint64_t done, const std::string& tail, bool final);

  const Mode mode_;
  const std::string label_, unit_;
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start_ = Clock::now();
  Clock::time_point last_draw_{};
  // (time, done, fraction) samples of the last few seconds: the rate and the ETA are taken over
  // this window, so they follow changes of speed instead of averaging from the start.
  struct Sample {
    Clock::time_point t;
    uint64_t done;
    double fraction;
  };
  std::deque<Sample> window_;
  size_t last_len_ = 0;
};

}  // namespace locd::locctl
