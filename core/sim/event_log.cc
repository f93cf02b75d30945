#include "core/sim/event_log.h"

#include <cmath>
#include <cstdio>
#include <fstream>

#include <nlohmann/json.hpp>

#include "core/sim/json_schema.h"

namespace locd::sim {
namespace {

using ojson = nlohmann::ordered_json;

ojson PayloadJson(const EventPayload& p) {
  ojson o;
  if (const auto* u = std::get_if<OdometryIncrement>(&p)) {
    o["dx"] = u->dx;
    o["dy"] = u->dy;
    o["dtheta"] = u->dtheta;
    o["dphi_e"] = u->dphi_e;
  } else if (const auto* m = std::get_if<ImuIncrement>(&p)) {
    o["dvx"] = m->dvx;
    o["dvy"] = m->dvy;
    o["dtheta"] = m->dtheta;
  } else if (const auto* r = std::get_if<RfidScanEvent>(&p)) {
    o["tag_ids"] = ojson::array();
    for (const auto& id : r->tag_ids) o["tag_ids"].push_back(id);
  } else if (const auto* f = std::get_if<PoseFix>(&p)) {
    o["x"] = f->x;
    o["y"] = f->y;
    if (f->has_theta) o["theta"] = f->theta;
    o["covariance"] = ojson::array();
    for (size_t i = 0; i < f->dim(); ++i)
      for (size_t k = 0; k < f->dim(); ++k) o["covariance"].push_back(f->Cov(i, k));
  } else {
    const auto& w = std::get<WifiScanEvent>(p);
    o["readings"] = ojson::array();
    for (const auto& rd : w.readings) {
      ojson e;
      e["ap_id"] = rd.ap_id;
      e["rssi_dbm"] = rd.rssi_dbm;
      o["readings"].push_back(e);
    }
  }
  return o;
}

EventPayload ParsePayload(const std::string& kind, const JsonNode& n) {
  if (kind == "odometry") {
    n.CheckKeys({"dx", "dy", "dtheta", "dphi_e"});
    return OdometryIncrement{n.Number("dx"), n.Number("dy"), n.Number("dtheta"), n.NumberOr("dphi_e", 0)};
  }
  if (kind == "imu") {
    n.CheckKeys({"dvx", "dvy", "dtheta"});
    return ImuIncrement{n.Number("dvx"), n.Number("dvy"), n.Number("dtheta")};
  }
  if (kind == "rfid") {
    n.CheckKeys({"tag_ids"});
    RfidScanEvent r;
    JsonNode ids = n.Get("tag_ids");
    for (size_t i = 0; i < ids.size(); ++i) r.tag_ids.push_back(ids.At(i).String());
    return r;
  }
  if (kind == "pose_fix") {
    n.CheckKeys({"x", "y", "theta", "covariance"});
    JsonNode c = n.Get("covariance");
    std::vector<double> cov;
    for (size_t i = 0; i < c.size(); ++i) cov.push_back(c.At(i).Number());
    const bool has_theta = n.Has("theta");
    const double theta = has_theta ? n.Number("theta") : 0.0;
    auto f = MakePoseFix(n.Number("x"), n.Number("y"), has_theta ? &theta : nullptr, cov.data(), cov.size());
    if (!f.ok()) n.Fail(f.status().message());
    return *f;
  }
  n.CheckKeys({"readings"});
  WifiScanEvent w;
  JsonNode rs = n.Get("readings");
  for (size_t i = 0; i < rs.size(); ++i) {
    JsonNode e = rs.At(i);
    e.CheckKeys({"ap_id", "rssi_dbm"});
    w.readings.push_back({e.Get("ap_id").String(), e.Number("rssi_dbm")});
  }
  return w;
}

// Device time as written: the exact decimal of its integer nanoseconds ("0.06", "12.000000001"),
// which QuantizeTime() maps back to the same double.
std::string FormatTime(double t) {
  const int64_t ns = NanosFromSeconds(t);
  const int64_t s = ns / 1'000'000'000, frac = ns % 1'000'000'000;
  char buf[48];
  std::snprintf(buf, sizeof buf, "%lld.%09lld", static_cast<long long>(s), static_cast<long long>(frac));
  std::string out(buf);
  while (out.size() > 1 && out.back() == '0' && out[out.size() - 2] != '.') out.pop_back();
  return out;
}

}  // namespace

std::string FormatRecord(const LogRecord& r) {
  ojson o;
  o["device"] = r.device;
  if (r.kind == LogRecord::Kind::kEvent) {
    o["seq"] = r.seq;
    o[PayloadName(r.event.payload)] = PayloadJson(r.event.payload);
  } else {
    ojson p;
    p["x"] = r.truth.x;
    p["y"] = r.truth.y;
    p["theta"] = r.truth.theta;
    o["truth"] = p;
  }
  return "{\"t\":" + FormatTime(r.t) + "," + o.dump().substr(1);
}

void EventLogWriter::WriteHeader(const LogHeader& h) {
  ojson o;
  o["format"] = kLogFormat;
  o["version"] = kLogVersion;
  o["scenario"] = h.scenario;
  o["seed"] = h.seed;
  o["devices"] = h.devices;
  *out_ << o.dump() << '\n';
}

void EventLogWriter::Write(const LogRecord& r) { *out_ << FormatRecord(r) << '\n'; }

Status EventLogWriter::status() const {
  if (!*out_) return Status::Unavailable("write to the event log failed");
  return Status::Ok();
}

Status EventLogReader::Fail(const std::string& msg) const {
  return Status::InvalidArgument(name_ + ":" + std::to_string(line_) + ": " + msg);
}

Status EventLogReader::ReadHeader(LogHeader* h) {
  std::string line;
  if (!std::getline(*in_, line)) return Status::InvalidArgument(name_ + ": empty log (no header line)");
  ++line_;
  auto j = ParseJsonLine(line, name_, line_);
  if (!j.ok()) return j.status();
  try {
    JsonNode n(*j, "");
    if (!n.is_object()) n.Fail("expected the header object");
    n.CheckKeys({"format", "version", "scenario", "seed", "devices"});
    if (n.Get("format").String() != kLogFormat)
      n.Get("format").Fail(std::string("expected \"") + kLogFormat + "\"");
    const int64_t v = n.Get("version").Int();
    if (v != kLogVersion) n.Get("version").Fail("unsupported version " + std::to_string(v));
    h->scenario = n.StringOr("scenario", "");
    const int64_t seed = n.IntOr("seed", 0);
    if (seed < 0) n.Get("seed").Fail("must be >= 0");
    h->seed = static_cast<uint64_t>(seed);
    h->devices.clear();
    if (auto d = n.Find("devices"))
      for (size_t i = 0; i < d->size(); ++i) h->devices.push_back(d->At(i).String());
  } catch (const SchemaError& e) {
    return Fail(e.message);
  }
  return Status::Ok();
}

Status EventLogReader::Next(LogRecord* r, bool* eof) {
  std::string line;
  *eof = false;
  while (true) {
    if (!std::getline(*in_, line)) {
      *eof = true;
      return Status::Ok();
    }
    ++line_;
    if (line.find_first_not_of(" \t\r") != std::string::npos) break;  // skip blank lines
  }
  auto j = ParseJsonLine(line, name_, line_);
  if (!j.ok()) return j.status();
  try {
    JsonNode n(*j, "");
    if (!n.is_object()) n.Fail(std::string("expected an object, got ") + JsonTypeName(*j));
    n.CheckKeys({"t", "device", "seq", "odometry", "imu", "rfid", "wifi", "pose_fix", "truth"});
    const double t = QuantizeTime(n.Number("t"));
    if (t < 0) n.Get("t").Fail("must be >= 0");
    if (t < last_t_)
      n.Get("t").Fail("goes backwards (previous record at " + std::to_string(last_t_) + " s)");
    LogRecord out;
    out.t = t;
    out.line = line_;
    out.device = n.Get("device").String();
    if (out.device.empty()) n.Get("device").Fail("must not be empty");
    const char* kinds[] = {"odometry", "imu", "rfid", "wifi", "pose_fix", "truth"};
    const char* kind = nullptr;
    for (const char* k : kinds) {
      if (!n.Has(k)) continue;
      if (kind) n.Fail(std::string("has both \"") + kind + "\" and \"" + k + "\"");
      kind = k;
    }
    if (!kind) n.Fail("needs one of odometry, imu, rfid, wifi, pose_fix, truth");
    if (std::string(kind) == "truth") {
      if (n.Has("seq")) n.Get("seq").Fail("truth lines carry no seq");
      JsonNode p = n.Get("truth");
      p.CheckKeys({"x", "y", "theta"});
      out.kind = LogRecord::Kind::kTruth;
      out.truth = {p.Number("x"), p.Number("y"), p.Number("theta")};
    } else {
      out.kind = LogRecord::Kind::kEvent;
      const int64_t seq = n.Get("seq").Int();
      uint64_t& last = last_seq_[out.device];
      if (seq < 1 || static_cast<uint64_t>(seq) != last + 1)
        n.Get("seq").Fail("expected " + std::to_string(last + 1) + " for device '" + out.device +
                          "', got " + std::to_string(seq));
      last = static_cast<uint64_t>(seq);
      out.seq = last;
      out.event.t = t;
      out.event.payload = ParsePayload(kind, n.Get(kind));
    }
    last_t_ = t;
    *r = std::move(out);
  } catch (const SchemaError& e) {
    return Fail(e.message);
  }
  return Status::Ok();
}

StatusOr<EventLog> ReadEventLogFile(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return Status::NotFound(path + ": cannot open event log");
  EventLogReader reader(&in, path);
  EventLog log;
  LOCD_RETURN_IF_ERROR(reader.ReadHeader(&log.header));
  while (true) {
    LogRecord r;
    bool eof = false;
    LOCD_RETURN_IF_ERROR(reader.Next(&r, &eof));
    if (eof) break;
    log.records.push_back(std::move(r));
  }
  return log;
}

Status WriteEventLogFile(const std::string& path, const EventLog& log) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return Status::Unavailable(path + ": cannot create event log");
  EventLogWriter w(&out);
  w.WriteHeader(log.header);
  for (const LogRecord& r : log.records) w.Write(r);
  out.flush();
  if (!out) return Status::Unavailable(path + ": write failed");
  return Status::Ok();
}

}  // namespace locd::sim
