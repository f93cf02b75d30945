// Proto input for the fuzz targets that read protobuf bytes (ingest_batch, log_record,
// site_map).
#pragma once

#include <google/protobuf/stubs/logging.h>

#include <cstddef>
#include <cstdint>

namespace locd::fuzz {

// Parses `m` from the input; false if the bytes are not a message of its type. Protobuf's own
// log lines (invalid UTF-8 in a string field, ...) are silenced: a parse failure is an answer.
template <class Message>
bool ParseInput(const uint8_t* data, size_t size, Message* m) {
  static const bool quiet = [] {
    google::protobuf::SetLogHandler(nullptr);
    return true;
  }();
  (void)quiet;
  return m->ParseFromArray(data, static_cast<int>(size));
}

}  // namespace locd::fuzz
