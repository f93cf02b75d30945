// Text for error messages that echo input: bounded and printable, so a 100 KB name or a
// number with 310 digits never reaches a client's metadata limit or a log line raw.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

namespace locd {

// `v` with at most 6 significant digits ("1e+300", "0.05", "nan").
std::string FormatNumber(double v);

// `s` for a message: non-printable bytes (newlines, quotes, controls, non-ASCII) as \xHH
// escapes (\n, \t, \\ and \' as such), cut after `max` input bytes with "...(N bytes)".
std::string EscapeForMessage(std::string_view s, size_t max = 64);

}  // namespace locd
