// ByteWriter and ByteReader: a small binary encoding for durable records (estimator state
// snapshots). Integers are little-endian; a double is its exact IEEE-754 bit pattern as a
// u64 (so NaN payloads, -0.0 and infinities survive); a string is a u32 length and its
// bytes; a fixed-size Eigen matrix is its coefficients in column-major order.
//
// ByteReader never reads past the end of its input and never allocates more than the input
// could hold: a string length or an element count is checked against the bytes that remain
// before anything is allocated. The first failure (truncation, a bad value, or one reported
// by the caller with Fail()) is sticky: every later read fails too and leaves its output
// unchanged, so a decoder can read a group of fields and check ok() / status() once, as
// long as it checks before it uses a count or an index it has read.
//
// Thread safety: neither class is thread-safe; a ByteReader does not own its input, which
// must outlive it.
#pragma once

#include <Eigen/Core>
#include <bit>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <type_traits>

#include "core/common/status.h"

namespace locd {

class ByteWriter {
 public:
  // Appends to *out (not owned; must outlive the writer).
  explicit ByteWriter(std::string* out) : out_(out) {}

  void U8(uint8_t v) { out_->push_back(static_cast<char>(v)); }
  void Bool(bool v) { U8(v ? 1 : 0); }
  void U32(uint32_t v) { Le(v, 4); }
  void U64(uint64_t v) { Le(v, 8); }
  void I64(int64_t v) { U64(static_cast<uint64_t>(v)); }
  void F64(double v) { U64(std::bit_cast<uint64_t>(v)); }
  void F64Array(const double* v, size_t n) {
    out_->reserve(out_->size() + 8 * n);
    for (size_t i = 0; i < n; ++i) F64(v[i]);
  }
  // u32 length, then the bytes. `s` must be shorter than 4 GiB.
  void Str(std::string_view s) {
    U32(static_cast<uint32_t>(s.size()));
    out_->append(s.data(), s.size());
  }
  // A fixed-size matrix, column-major.
  template <typename Derived>
  void Mat(const Eigen::MatrixBase<Derived>& m) {
    static_assert(Derived::SizeAtCompileTime != Eigen::Dynamic, "fixed-size matrices only");
    for (Eigen::Index c = 0; c < m.cols(); ++c)
      for (Eigen::Index r = 0; r < m.rows(); ++r) F64(m(r, c));
  }

  size_t size() const { return out_->size(); }

 private:
  void Le(uint64_t v, int bytes) {
    char b[8];
    for (int i = 0; i < bytes; ++i) b[i] = static_cast<char>((v >> (8 * i)) & 0xff);
    out_->append(b, bytes);
  }

  std::string* out_;
};

class ByteReader {
 public:
  // Reads `in` (not owned; must outlive the reader).
  explicit ByteReader(std::string_view in) : in_(in) {}

  // Each read returns true, stores the value and advances iff the reader has not failed and
  // enough bytes remain; otherwise the reader fails ("truncated ...") and the output is left
  // unchanged.
  bool U8(uint8_t* v) { return Read(1, v); }
  // One byte, 0 or 1; any other value fails the reader.
  bool Bool(bool* v) {
    uint8_t b;
    if (!U8(&b)) return false;
    if (b > 1) return Fail("byte " + std::to_string(pos_ - 1) + ": " + std::to_string(b) + " is not a bool");
    *v = b == 1;
    return true;
  }
  bool U32(uint32_t* v) { return Read(4, v); }
  bool U64(uint64_t* v) { return Read(8, v); }
  bool I64(int64_t* v) { return Read(8, v); }
  bool F64(double* v) { return Read(8, v); }
  // n doubles into v[0..n), all or nothing.
  bool F64Array(double* v, size_t n) {
    if (!Need(n, 8)) return false;
    for (size_t i = 0; i < n; ++i) F64(&v[i]);
    return true;
  }
  // u32 length, then the bytes; fails without allocating if the length exceeds remaining().
  bool Str(std::string* s) {
    uint32_t n;
    if (!U32(&n) || !Need(n, 1)) return false;
    s->assign(in_.data() + pos_, n);
    pos_ += n;
    return true;
  }
  // A u32 element count, accepted iff n <= max and n elements of at least `min_elem_bytes`
  // each fit in what remains (so a corrupt count never causes a large allocation).
  // `what` names the count in the failure message.
  bool Count(uint32_t* n, uint32_t max, size_t min_elem_bytes, std::string_view what) {
    uint32_t v;
    if (!U32(&v)) return false;
    if (v > max)
      return Fail(std::string(what) + ": count " + std::to_string(v) + " exceeds the maximum " +
                  std::to_string(max));
    if (!Need(v, min_elem_bytes)) return false;
    *n = v;
    return true;
  }
  // A fixed-size matrix, column-major, all or nothing.
  template <typename Derived>
  bool Mat(Eigen::PlainObjectBase<Derived>* m) {
    static_assert(Derived::SizeAtCompileTime != Eigen::Dynamic, "fixed-size matrices only");
    if (!Need(Derived::SizeAtCompileTime, 8)) return false;
    for (Eigen::Index c = 0; c < m->cols(); ++c)
      for (Eigen::Index r = 0; r < m->rows(); ++r) F64(&m->coeffRef(r, c));
    return true;
  }

  // Fails the reader with `message` unless it has failed already (the first failure is
  // kept). Returns false, so that a decoder can write `return r.Fail("...")`.
  bool Fail(std::string message) {
    if (ok_) {
      ok_ = false;
      error_ = std::move(message);
    }
    return false;
  }

  bool ok() const { return ok_; }
  bool empty() const { return pos_ == in_.size(); }
  size_t offset() const { return pos_; }
  size_t remaining() const { return in_.size() - pos_; }
  // OK while no read has failed; otherwise INVALID_ARGUMENT with the first failure.
  Status status() const { return ok_ ? Status::Ok() : Status::InvalidArgument(error_); }

 private:
  // True iff n elements of `size` bytes each remain; otherwise fails the reader.
  bool Need(uint64_t n, size_t size) {
    if (!ok_) return false;
    if (size != 0 && n > remaining() / size)
      return Fail("truncated: needs " + std::to_string(n * size) + " bytes at byte " + std::to_string(pos_) +
                  ", " + std::to_string(remaining()) + " left");
    return true;
  }
  // A little-endian integer of `bytes` bytes into *v (a double: its bit pattern).
  template <typename T>
  bool Read(int bytes, T* v) {
    if (!Need(bytes, 1)) return false;
    uint64_t x = 0;
    for (int i = 0; i < bytes; ++i) x |= static_cast<uint64_t>(static_cast<unsigned char>(in_[pos_ + i])) << (8 * i);
    pos_ += bytes;
    if constexpr (std::is_same_v<T, double>) {
      *v = std::bit_cast<double>(x);
    } else {
      *v = static_cast<T>(x);
    }
    return true;
  }

  std::string_view in_;
  size_t pos_ = 0;
  bool ok_ = true;
  std::string error_;
};

}  // namespace locd
