#include "core/filters/cekf.h"

#include <Eigen/Cholesky>
#include <cmath>
#include <limits>

#include "core/common/byte_io.h"
#include "core/filters/rfid_common.h"
#include "core/filters/state_io.h"

namespace locd {

StatusOr<Cekf::Options> Cekf::OptionsFrom(const DeviceConfig& cfg) {
  // cfg.filter.miss_reads is checked with the whole config (ValidateDeviceConfig) by Create.
  Options o;
  o.miss_reads = cfg.filter.miss_reads;
  return o;
}

StatusOr<std::unique_ptr<Estimator>> Cekf::Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg) {
  LOCD_ASSIGN_OR_RETURN(const Options options, OptionsFrom(cfg));
  return Create(std::move(map), cfg, options);
}

StatusOr<std::unique_ptr<Estimator>> Cekf::Create(std::shared_ptr<const SiteMap> map, const DeviceConfig& cfg,
                                                  const Options& options) {
  LOCD_RETURN_IF_ERROR(ValidateRfidSetup(map.get(), cfg));
  if (options.miss_reads < 1) return Status::InvalidArgument("cekf.miss_reads: must be >= 1");
  if (!(options.case3_horizon > 0) || !std::isfinite(options.case3_horizon))
    return Status::InvalidArgument("cekf.case3_horizon: must be > 0 and finite");
  LOCD_ASSIGN_OR_RETURN(DetectionRegion region, DetectionRegion::Create(cfg.reader));
  return std::unique_ptr<Estimator>(new Cekf(std::move(map), cfg, region, options));
}

std::unique_ptr<Estimator> Cekf::Clone() const { return std::unique_ptr<Estimator>(new Cekf(*this)); }

void Cekf::DoSaveState(ByteWriter& w) const {
  RfidKalmanFilter::DoSaveState(w);
  w.U32(static_cast<uint32_t>(contacts_.n));
  for (int k = 0; k < contacts_.n; ++k) {
    w.U32(contacts_.c[k].tag);
    w.F64(contacts_.c[k].last_seen);
    w.U32(static_cast<uint32_t>(contacts_.c[k].missed));
  }
  w.I64(stats_.updates);
  w.I64(stats_.case2_rows);
  w.I64(stats_.case3_rows);
}

Status Cekf::DoLoadState(ByteReader& r) {
  LOCD_RETURN_IF_ERROR(RfidKalmanFilter::DoLoadState(r));
  const size_t num_tags = map_->tags().size();
  ReadSmallInt(r, kMaxContacts, &contacts_.n, "contacts");
  for (int k = 0; k < contacts_.n && r.ok(); ++k) {
    Contact& c = contacts_.c[k];
    ReadIndex(r, num_tags, &c.tag, "contact tag");
    ReadFinite(r, &c.last_seen, "contact last_seen");
    ReadSmallInt(r, std::numeric_limits<int>::max(), &c.missed, "contact missed");
  }
  ReadCounter(r, &stats_.updates, "stats.updates");
  ReadCounter(r, &stats_.case2_rows, "stats.case2_rows");
  ReadCounter(r, &stats_.case3_rows, "stats.case3_rows");
  return r.status();
}

Status Cekf::AdoptState(Estimator& loaded) {
  LOCD_RETURN_IF_ERROR(CheckAdoptable(typeid(Cekf), loaded));
  *this = static_cast<Cekf&>(loaded);
  return Status::Ok();
}

Cekf::Contact* Cekf::Contacts::FindOrInsert(TagIndex i) {
  for (int k = 0; k < n; ++k)
    if (c[k].tag == i) return &c[k];
  int slot = n;
  if (n == kMaxContacts) {
    slot = 0;
    for (int k = 1; k < n; ++k)
      if (c[k].last_seen < c[slot].last_seen) slot = k;
  } else {
    ++n;
  }
  c[slot] = Contact{i, 0, 0};
  return &c[slot];
}

void Cekf::OnTrackingStarted(double t, const RfidScan& z) {
  contacts_.n = 0;
  for (TagIndex i : z.tags) {
    Contact* c = contacts_.FindOrInsert(i);
    c->last_seen = t;
    c->missed = 0;
  }
}

Status Cekf::ApplyConstraints(const Constraint* rows, int m, Vec3* x, Mat3* P) const {
  using MatG = Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxRows, 3>;
  using MatS = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMaxRows, kMaxRows>;
  using VecM = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxRows, 1>;
  MatG G(m, 3);
  VecM r(m), Rv(m);
  for (int k = 0; k < m; ++k) {
    const Vec2& t = map_->tag(rows[k].tag).pos;
    const Vec2 zhat = region_.h(*x, t) + rows[k].shift;
    const RowVec2 V = region_.dg_dz(zhat);                 // eq. 16
    G.row(k) = V * region_.dh_dx(*x, t);                   // eq. 15
    r(k) = region_.g(zhat) - rows[k].target;               // g(h(x, t_i, 0)) - 0
    Rv(k) = (V * TagR(rows[k].tag) * V.transpose())(0, 0) + rows[k].extra_var;  // V R V^T
  }
  // Eq. 9, K = P G^T S^-1 via LDLT of S = G P G^T + V R V^T.
  const Eigen::Matrix<double, Eigen::Dynamic, 3, 0, kMaxRows, 3> GP = G * (*P);
  MatS S = GP * G.transpose();
  S.diagonal() += Rv;
  Eigen::LDLT<MatS> ldlt(S);
  if (ldlt.info() != Eigen::Success || !(ldlt.vectorD().array() > 0).all())
    return Status::Internal("innovation covariance is not positive definite");
  const MatG Kt = ldlt.solve(GP);  // K^T = S^-1 G P
  const Eigen::Matrix<double, 3, Eigen::Dynamic, 0, 3, kMaxRows> K = Kt.transpose();
  *x -= K * r;  // eq. 9
  const Mat3 IKG = Mat3::Identity() - K * G;
  *P = IKG * (*P) * IKG.transpose() + K * Rv.asDiagonal() * K.transpose();  // eq. 9 (Joseph form)
  return Status::Ok();
}

int Cekf::CollectConstraints(double t, const RfidScan& z, const Vec3& x, const TagIndex* skip, int n_skip,
                             Contacts* contacts, Constraint* rows, int* case2, int* case3) const {
  int m = 0;
  // Read tags: cases 1 and 2.
  for (TagIndex i : z.tags) {
    Contact* c = contacts->FindOrInsert(i);
    c->last_seen = t;
    c->missed = 0;
    if (m < kMaxRows && region_.g(region_.h(x, map_->tag(i).pos)) > 0) {
      rows[m++] = Constraint{i, 0, 0, Vec2::Zero()};  // case 2
      ++*case2;
    }
  }
  // Contacts not read in this cycle: case 3.
  for (int k = contacts->n - 1; k >= 0; --k) {
    Contact& c = contacts->c[k];
    if (ScanHas(z, c.tag)) continue;
    bool skipped = false;
    for (int j = 0; j < n_skip; ++j) skipped |= skip[j] == c.tag;
    if (skipped) {
      contacts->Remove(k);
      continue;
    }
    if (++c.missed < options_.miss_reads) continue;
    const bool inside = region_.g(region_.h(x, map_->tag(c.tag).pos)) < 0;
    if (!inside || t - c.last_seen > options_.case3_horizon) {
      contacts->Remove(k);
      continue;
    }
    if (m < kMaxRows) {
      rows[m++] = Constraint{c.tag, 0, 0, Vec2::Zero()};  // case 3
      ++*case3;
    }
  }
  return m;
}

Status Cekf::Update(double t, const RfidScan& z) {
  Contacts contacts = contacts_;
  Constraint rows[kMaxRows];
  int case2 = 0, case3 = 0;
  const int m = CollectConstraints(t, z, x_, nullptr, 0, &contacts, rows, &case2, &case3);
  if (m > 0) {
    Vec3 x = x_;
    Mat3 P = P_;
    Status st = ApplyConstraints(rows, m, &x, &P);
    if (!st.ok()) return Diverge("constraint update", st);
    LOCD_RETURN_IF_ERROR(CommitState(x, P, "constraint update"));
    ++stats_.updates;
    stats_.case2_rows += case2;
    stats_.case3_rows += case3;
  }
  contacts_ = contacts;
  return Status::Ok();
}

}  // namespace locd
