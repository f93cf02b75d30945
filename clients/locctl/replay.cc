// locctl replay: streams a locsim event log (core/sim/event_log.h) into the daemon.
//
// Every event keeps its log seq and its time (rounded through nanoseconds exactly as
// `locsim replay` rounds it), so the daemon's poses equal the offline replay's. Truth lines
// are skipped. With --realtime the events are paced by their timestamps.
#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <thread>

#include <nlohmann/json.hpp>

#include "clients/client/convert.h"
#include "clients/client/ingest_session.h"
#include "clients/locctl/commands.h"
#include "clients/locctl/progress.h"
#include "core/sim/event_log.h"

namespace locd::locctl {

int RunReplay(const GlobalFlags& g, const ReplayFlags& f) {
  Status st = client::ParseSiteName(f.site, "--site", nullptr, nullptr);
  if (!st.ok()) return Report(st);
  std::map<std::string, std::string> rename;
  for (const std::string& m : f.device_map) {
    const size_t eq = m.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == m.size())
      return Report(Status::InvalidArgument("--device: expected LOGDEV=DEVICE, got '" + m + "'"));
    rename[m.substr(0, eq)] = m.substr(eq + 1);
  }
  if (f.speed <= 0) return Report(Status::InvalidArgument("--speed: must be > 0"));
  std::ifstream in(f.log);
  if (!in) return Report(Status::NotFound(f.log + ": cannot open file"));
  sim::EventLogReader reader(&in, f.log);
  sim::LogHeader header;
  st = reader.ReadHeader(&header);
  if (!st.ok()) return Report(st);

  auto conn = client::Connection::Create(g.conn);
  if (!conn.ok()) return Report(conn.status());
  client::IngestOptions opts;
  opts.site = f.site;
  opts.max_batch_events = std::max<size_t>(1, f.batch_events);
  client::IngestSession session(conn->get(), opts);

  // Progress by the share of the file read (the event count is not known before the end).
  std::error_code size_error;
  const double file_bytes = static_cast<double>(std::filesystem::file_size(f.log, size_error));
  Progress progress(Progress::ModeFor(g.json, f.progress), "replay", "events");
  auto acked = [&session] {
    const client::IngestStats s = session.stats();
    return "acked " + Progress::Human(static_cast<double>(s.events_accepted + s.duplicates + s.events_refused));
  };
  auto fraction = [&] {
    const auto pos = in.tellg();
    return size_error || file_bytes <= 0 || pos < 0 ? -1.0 : static_cast<double>(pos) / file_bytes;
  };

  const auto wall0 = std::chrono::steady_clock::now();
  bool have_t0 = false;
  double t0 = 0;
  uint64_t events = 0;
  std::map<std::string, uint64_t> last_seq;  // site device -> last seq sent
  sim::LogRecord r;
  for (;;) {
    bool eof = false;
    st = reader.Next(&r, &eof);
    if (!st.ok()) return Report(st);
    if (eof) break;
    if (r.kind != sim::LogRecord::Kind::kEvent) continue;
    if (f.realtime) {
      if (!have_t0) {
        t0 = r.t;
        have_t0 = true;
      }
      const auto due = wall0 + std::chrono::microseconds(static_cast<int64_t>((r.t - t0) / f.speed * 1e6));
      if (due > std::chrono::steady_clock::now() + std::chrono::milliseconds(2)) {
        st = session.Flush();
        if (!st.ok()) return Report(st);
        std::this_thread::sleep_until(due);
      }
    }
    auto it = rename.find(r.device);
    const std::string& device = it == rename.end() ? r.device : it->second;
    locd::v1::Event e;
    convert::EventToProto(r.event, device, r.seq, &e);
    st = session.AddProto(std::move(e));
    if (!st.ok()) return Report(st);
    last_seq[device] = r.seq;
    ++events;
    if ((events & 255) == 0) progress.Update(fraction(), events, acked());
  }
  st = session.Flush(/*server_flush=*/!f.no_flush);
  if (st.ok()) st = session.Close(120);
  progress.Finish(1.0, events, acked());
  const double elapsed =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  const client::IngestStats s = session.stats();
  const Status refused = session.first_error();
  if (g.json) {
    nlohmann::ordered_json j;
    j["log"] = f.log;
    j["site"] = f.site;
    j["events"] = events;
    j["accepted"] = s.events_accepted;
    j["duplicates"] = s.duplicates;
    j["rejected"] = s.rejected;
    j["refused"] = s.events_refused;
    j["batches"] = s.batches_sent;
    j["reconnects"] = s.reconnects;
    j["seconds"] = elapsed;
    j["events_per_second"] = elapsed > 0 ? events / elapsed : 0.0;
    nlohmann::ordered_json devs = nlohmann::ordered_json::object();
    for (const auto& [d, seq] : last_seq) devs[d] = {{"last_seq", seq}, {"accepted_seq", session.AcceptedSeq(d)}};
    j["devices"] = devs;
    if (!refused.ok()) j["first_error"] = refused.ToString();
    if (!st.ok()) j["error"] = st.ToString();
    std::cout << j.dump() << "\n";
  } else {
    std::cout << "replayed " << events << " events of " << f.log << " into " << f.site << " in " << elapsed
              << " s (" << static_cast<uint64_t>(elapsed > 0 ? events / elapsed : 0) << " events/s): accepted "
              << s.events_accepted << ", duplicates " << s.duplicates << ", rejected " << s.rejected
              << ", refused " << s.events_refused << "\n";
    for (const auto& [d, seq] : last_seq)
      std::cout << "  " << d << ": last seq " << seq << ", acknowledged " << session.AcceptedSeq(d) << "\n";
    if (!refused.ok()) std::cerr << "locctl: a batch was refused: " << refused.ToString() << "\n";
  }
  if (!st.ok()) return Report(st);
  return refused.ok() && s.rejected == 0 ? 0 : 1;
}

}  // namespace locd::locctl
