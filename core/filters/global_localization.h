// Two-tag global localization (paper 1, section IV-D, eq. 13), shared by every RFID filter
// so that all of them start at the same moment ("All estimators are started after detecting
// the second tag").
//
// Procedure. Odometry is integrated in a local frame (eq. 20) from the moment of Reset().
// At the first read of the first tag T_i the local pose x^l_i is remembered and a local
// covariance P^l is started at 0 and propagated with eq. 22, so that at the first read of a
// second, distinct tag T_j it holds the odometry error of x^l_j relative to x^l_i.
//
// Tag position at a first read. In the antenna frame the tag is somewhere in A; we use the
// first two moments (z^_k, Sigma_k) of where it is:
//   - "entry" model, when the antenna moved during the last read period and the previous read
//     did not see the tag: the tag has just crossed the front border of A; its lateral offset
//     is uniform over A's shadow and it moved inwards by U[0, travel]
//     (DetectionRegion::EntryMoments). For a disk of radius r moving straight:
//     z^ = (pi/4) r ahead, var = 0.05 r^2 along and r^2/3 across the motion;
//   - "area" model otherwise (vehicle standing on the tag at the first read, or the first read
//     after Reset): the uniform fit over A (QuantizedFit: z^ = mu, Sigma; disk: r^2/4 I).
// Each tag's position error eps_k (true z minus z^_k) has covariance C_k = Sigma_k + R_k
// (R_k = reader R plus the tag's placement variance).
//
// Estimated local tag positions: tau_k = p^l_k + R(th^l_k) b_k with b_k = a + R(phi) z^_k
// (a, phi: antenna offset and rotation). With D = t_j - t_i (world) and d = tau_j - tau_i
// (local), L = |d| and n = (-d_y, d_x)/L,
//   theta = th^l_j + atan2(D_y, D_x) - atan2(d_y, d_x)            (eq. 13)
//   p     = t_j - R(theta) b_j                                     (tag j at z^_j)
//
// Initial covariance, by linearizing theta and p in (eps_i, eps_j, e_o), with e_o = (dp, dth)
// the odometry error of x^l_j relative to x^l_i (covariance P^l):
//   dtheta = -n^T R(th^l_i + phi) eps_i / L + n^T R(th^l_j + phi) eps_j / L
//            - n^T dp / L + (1 - n^T S R(th^l_j) b_j / L) dth,      S = [0 -1; 1 0]
//   dp     = R(theta + phi) eps_j - S R(theta) b_j dtheta
//   P0 = J_i C_i J_i^T + J_j C_j J_j^T + J_o P^l J_o^T.
// So the heading variance is the lateral spread of the two tag positions over the baseline
// squared (the quantization of Dx, Dy by the detection region), and the position variance is
// the spread of tag j in A (rotated) plus the lever arm b_j times the heading error. For the
// paper's reader 2 (r = 0.1 m, 0.25 m grid, starting on T_i, driving to the next tag) this
// gives sigma_theta ~ 0.076 m / 0.235 m ~ 0.33 rad, which covers the ~10 deg error the paper
// reports after global localization.
//
// Geometric bound (tested): if the true tag positions are in A, |eps_k| <= e_k where e_k is
// the largest distance from z^_k to a point of A, and the heading error is at most
// asin((e_i + e_j) / L) when e_i + e_j < L.
//
// A second tag read in the same cycle as the first, or whose estimated local baseline is
// shorter than 1 mm, is not used (the heading would be undefined); localization waits for the
// next distinct tag. A result whose pose is not finite or whose covariance is not positive
// definite (degenerate geometry) is not returned: localization starts over (Reset).
//
// Rolling fixes. After a result the second detection becomes the first one (P^l restarts at
// 0), so every later first read of a distinct tag gives a new two-tag fix. Filters keep
// feeding it while they track: CarriedFix() is the latest fix carried forward by the odometry
// since, an estimate independent of the filter's own, used to re-draw the particles of a PF
// re-initialization and to recover a filter whose innovations say it diverged.
//
// Thread safety: not thread-safe; owned by one filter.
#pragma once

#include <optional>
#include <string>

#include "core/common/geometry.h"
#include "core/events/events.h"
#include "core/map/site_map.h"
#include "core/models/detection_region.h"
#include "core/models/odometry_model.h"
#include "core/models/quantized_fit.h"

namespace locd {

class ByteReader;
class ByteWriter;

class GlobalLocalization {
 public:
  // One first read of a tag: local pose, and the moments of z used for it.
  struct Detection {
    TagIndex tag = 0;
    Vec3 xl = Vec3::Zero();   // local pose at the read
    Vec2 zhat = Vec2::Zero();  // z^_k
    Mat2 C = Mat2::Zero();     // covariance of eps_k (Sigma_k + R_k)
    bool entry = false;        // true iff the entry model was used
    Vec3 xl_prev = Vec3::Zero();  // local pose at the previous read cycle (valid iff entry)
  };
  struct Result {
    Vec3 x = Vec3::Zero();
    Mat3 P = Mat3::Identity();
    Detection first, second;
    Mat3 P_odometry = Mat3::Zero();  // P^l: odometry error of x^l_j relative to x^l_i
  };

  GlobalLocalization(const DetectionRegion& region, const QuantizedFit& fit, const OdometryModel& odometry,
                     const Mat2& R);

  // Back to "no tag seen", local pose 0.
  void Reset();

  // Integrates one odometry increment in the local frame (eq. 20; eq. 22 once a first tag has
  // been read). u must be finite (the caller validates).
  void Predict(const OdometryIncrement& u);

  // Processes one read cycle (tag indices valid for `map`, checked by the caller). Returns the
  // global pose and covariance iff this cycle completed a two-tag fix (finite pose, positive
  // definite covariance); localization then rolls on (see above).
  std::optional<Result> Correct(const RfidScan& z, const SiteMap& map);

  // The latest fix carried forward to the current local pose: pose x_f (+) the local motion
  // since the fix, covariance J P_f J^T + (the odometry covariance since the fix, rotated into
  // the site frame). Empty until a first fix (and after Reset).
  struct Carried {
    Vec3 x = Vec3::Zero();
    Mat3 P = Mat3::Identity();
  };
  std::optional<Carried> CarriedFix() const;

  // "tracking since global localization from tags 'T1' and 'T2'".
  static std::string TrackingReason(const Result& r, const SiteMap& map);

  // Human-readable state, e.g. "waiting for a second distinct tag (first 'T3-4')".
  std::string reason(const SiteMap& map) const;

  const std::optional<Detection>& first() const { return first_; }
  const Vec3& local_pose() const { return xl_; }

  // Snapshot of the mutable state (estimator state records, see Estimator::SaveState).
  // LoadState reads what SaveState wrote, checking tag indices against `num_tags`; on failure
  // it fails `r` and returns false, leaving *this unchanged.
  void SaveState(ByteWriter& w) const;
  bool LoadState(ByteReader& r, size_t num_tags);
  // The same for a Result (the filters keep the one that started tracking).
  static void SaveResult(ByteWriter& w, const Result& res);
  static bool LoadResult(ByteReader& r, size_t num_tags, Result* res);

  // The closed-form pose of eq. 13 from two detections (exposed for tests).
  static Vec3 PoseFrom(const DetectionRegion& region, const Vec2& ti, const Vec2& tj, const Detection& di,
                       const Detection& dj);

 private:
  Detection MakeDetection(TagIndex tag, const SiteMap& map, bool seen_before) const;
  Vec2 AntennaLocal(const Vec3& xl) const;

  // Constant after construction.
  DetectionRegion region_;
  Vec2 mu_;
  Mat2 Sigma_;
  OdometryModel odometry_;
  Mat2 R_;

  // Mutable state.
  Vec3 xl_ = Vec3::Zero();
  Mat3 Pl_ = Mat3::Zero();
  bool have_prev_scan_ = false;
  Vec3 xl_prev_scan_ = Vec3::Zero();
  RfidScan prev_scan_;
  std::optional<Detection> first_;
  // The latest fix: pose, covariance and the local pose it was computed for (the second
  // detection's). Pl_ holds the odometry covariance since then.
  struct Fix {
    Vec3 x = Vec3::Zero();
    Mat3 P = Mat3::Zero();
    Vec3 xl = Vec3::Zero();
  };
  std::optional<Fix> fix_;
};

}  // namespace locd
