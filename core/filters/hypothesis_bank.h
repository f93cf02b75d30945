// The bookkeeping both hypothesis banks share (EkfWifiMh, CekfMh): a bank is a vector of
// Hypothesis<F> — one filter F and its log weight — and these are its normalized weights, the
// rescaling of the log weights, and the snapshot record of the hypotheses:
//   u32 n (1..max), then per hypothesis its log weight (f64) and its filter's own complete
//   state record (str, Estimator::SaveState).
// What each bank does with its hypotheses (split, prune, merge, the mixture's moments) stays
// with the bank.
//
// Thread safety: none (one device, one worker thread).
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "core/common/byte_io.h"
#include "core/common/status.h"
#include "core/filters/state_io.h"

namespace locd {

template <class F>
struct Hypothesis {
  std::unique_ptr<F> f;
  double logw = 0;  // log weight (unnormalized; the best is 0 after NormalizeLogWeights)
};

// A copy of `f` as its own type (Estimator::Clone returns the base).
template <class F>
std::unique_ptr<F> CloneAs(const F& f) {
  return std::unique_ptr<F>(static_cast<F*>(f.Clone().release()));
}

// The normalized weights exp(logw_j - max) / sum, in the bank's order (H: any hypothesis type
// with a member logw).
template <class H>
std::vector<double> BankWeights(const std::vector<H>& bank) {
  double mx = -INFINITY;
  for (const auto& h : bank) mx = std::max(mx, h.logw);
  std::vector<double> w;
  double sum = 0;
  for (const auto& h : bank) {
    w.push_back(std::exp(h.logw - mx));
    sum += w.back();
  }
  for (double& v : w) v /= sum;
  return w;
}

// Shifts the log weights so that the best is 0 (keeps them in range as likelihoods multiply).
template <class H>
void NormalizeLogWeights(std::vector<H>* bank) {
  double mx = -INFINITY;
  for (const auto& h : *bank) mx = std::max(mx, h.logw);
  for (auto& h : *bank) h.logw -= mx;
}

template <class F>
void SaveHypotheses(ByteWriter& w, const std::vector<Hypothesis<F>>& bank) {
  w.U32(static_cast<uint32_t>(bank.size()));
  std::string rec;
  for (const auto& h : bank) {
    w.F64(h.logw);
    rec.clear();
    h.f->SaveState(&rec);
    w.Str(rec);
  }
}

// Reads what SaveHypotheses wrote into *out (at most `max` hypotheses, at least one), each a
// copy of `prototype` (same configuration) loaded from its record. Errors name the hypothesis;
// *out is untouched on error.
template <class F>
Status LoadHypotheses(ByteReader& r, uint32_t max, const F& prototype, std::vector<Hypothesis<F>>* out) {
  uint32_t n = 0;
  if (!r.Count(&n, max, 12, "hypotheses")) return r.status();
  if (n == 0) return Status::InvalidArgument("hypotheses: none");
  std::vector<Hypothesis<F>> bank;
  bank.reserve(n);
  std::string rec;
  for (uint32_t j = 0; j < n; ++j) {
    double logw = 0;
    if (!ReadFinite(r, &logw, "hypothesis " + std::to_string(j) + " log weight") || !r.Str(&rec)) return r.status();
    std::unique_ptr<F> f = CloneAs(prototype);
    LOCD_RETURN_IF_ERROR(f->LoadState(rec).WithPrefix("hypothesis " + std::to_string(j)));
    bank.push_back({std::move(f), logw});
  }
  *out = std::move(bank);
  return Status::Ok();
}

}  // namespace locd
