// Fuzzes the JSON Lines event-log reader (core/sim/event_log.h): arbitrary text through
// ReadHeader and Next until the end or the first error.
//
// Properties beyond "no crash": every record read has a finite time >= 0, not going
// backwards, and seq = the device's previous seq + 1; what the writer makes of the records
// read is read back to the same header and records (FormatRecord equal), so `locsim record`
// output, `locsim replay` and `locctl replay` agree.
#include <cmath>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "core/sim/event_log.h"
#include "tests/fuzz/fuzz_util.h"

namespace locd::fuzz {
namespace {

constexpr size_t kMaxRecords = 5'000;

// Reads a whole log; returns false (and stops) at the first error.
bool ReadAll(const std::string& text, sim::LogHeader* h, std::vector<sim::LogRecord>* records) {
  std::istringstream in(text);
  sim::EventLogReader reader(&in, "fuzz.jsonl");
  if (!reader.ReadHeader(h).ok()) return false;
  while (records->size() < kMaxRecords) {
    sim::LogRecord r;
    bool eof = false;
    if (!reader.Next(&r, &eof).ok()) return false;
    if (eof) return true;
    records->push_back(std::move(r));
  }
  return true;
}

void TestOne(const uint8_t* data, size_t size) {
  sim::LogHeader h;
  std::vector<sim::LogRecord> records;
  ReadAll(std::string(Text(data, size)), &h, &records);  // the records before an error count too

  double last_t = 0;
  std::map<std::string, uint64_t> last_seq;
  for (const auto& r : records) {
    FUZZ_CHECK(std::isfinite(r.t) && r.t >= last_t, "line " + std::to_string(r.line) + ": time " + std::to_string(r.t));
    last_t = r.t;
    if (r.kind == sim::LogRecord::Kind::kEvent) {
      FUZZ_CHECK(r.event.t == r.t, "event time differs from the record's");
      FUZZ_CHECK(r.seq == ++last_seq[r.device], "line " + std::to_string(r.line) + ": seq " + std::to_string(r.seq));
    }
  }

  // Written again and read back: the same log.
  std::ostringstream out;
  sim::EventLogWriter w(&out);
  w.WriteHeader(h);
  for (const auto& r : records) w.Write(r);
  FUZZ_CHECK(w.status().ok(), "write failed");
  sim::LogHeader h2;
  std::vector<sim::LogRecord> again;
  FUZZ_CHECK(ReadAll(out.str(), &h2, &again), "written log does not read back:\n" + out.str());
  FUZZ_CHECK(h2.scenario == h.scenario && h2.seed == h.seed && h2.devices == h.devices, "header differs");
  FUZZ_CHECK(again.size() == records.size(), "record count differs");
  for (size_t i = 0; i < records.size(); ++i)
    FUZZ_CHECK(sim::FormatRecord(again[i]) == sim::FormatRecord(records[i]),
               "record " + std::to_string(i) + " differs: " + sim::FormatRecord(records[i]));
}

}  // namespace
}  // namespace locd::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  locd::fuzz::TestOne(data, size);
  return 0;
}
