// Self-collision of the chain: do two non-adjacent blocks overlap?
//
// Two squares are convex, so the separating axis theorem is exact: they are
// disjoint (or only touching) when their projections on one of the four edge
// normals overlap by no more than kCollisionTolerance_m.
//
// Most pairs are decided before the SAT by the distance d of the centres (a
// dot product instead of sixteen): a square of side a lies between its
// inscribed circle (radius a/2) and its circumscribed one (a/sqrt 2).
//   - d > a sqrt 2: the circumscribed circles are apart, so are the squares;
//     the SAT's best axis shows a gap (overlap <= 0 < tolerance).
//   - d < a - 2 tolerance: on every axis each shadow is at least a/2 either
//     side of its centre, the centres' shadows at most d apart, so every axis
//     overlaps by a - d > 2 tolerance and the SAT says "overlap".
// Both bounds sit at least one tolerance (1e-4 m, ~1000x float rounding here)
// from the SAT's own decision, so the answer is the SAT's, bit for bit in
// practice; only the band in between runs the SAT.
#include "kinematics.h"
#include "kinematics_internal.h"

namespace htetro {

using kin::Vec2;

namespace {

struct Square {
  Vec2 centre;
  Vec2 u;  // unit X axis of the block frame
  Vec2 v;  // unit Y axis
};

Square square_of(const Pose2& pose, kin::Rotation r) {
  return Square{Vec2{pose.x_m, pose.y_m}, Vec2{r.c, r.s}, Vec2{-r.s, r.c}};
}

float dot(Vec2 a, Vec2 b) { return a.x * b.x + a.y * b.y; }

// Half-width of a square's shadow on the unit axis n.
float shadow_half_m(const Square& sq, Vec2 n, float half_m) {
  return half_m * (kin::abs_f(dot(sq.u, n)) + kin::abs_f(dot(sq.v, n)));
}

// Depth of overlap of the two shadows on axis n (<= 0: a gap or contact).
float overlap_on_m(const Square& a, const Square& b, Vec2 n, float half_m) {
  const Vec2 d{b.centre.x - a.centre.x, b.centre.y - a.centre.y};
  return shadow_half_m(a, n, half_m) + shadow_half_m(b, n, half_m) - kin::abs_f(dot(d, n));
}

bool squares_overlap(const Square& a, const Square& b, float half_m) {
  const Vec2 axes[4] = {a.u, a.v, b.u, b.v};
  for (uint8_t k = 0; k < 4; ++k) {
    if (overlap_on_m(a, b, axes[k], half_m) <= kCollisionTolerance_m) return false;
  }
  return true;
}

// The largest gap of the two shadows over the four edge normals (the SAT's
// separation; negative: the smallest overlap).
float squares_gap_m(const Square& a, const Square& b, float half_m) {
  const Vec2 axes[4] = {a.u, a.v, b.u, b.v};
  float gap_m = -overlap_on_m(a, b, axes[0], half_m);
  for (uint8_t k = 1; k < 4; ++k) gap_m = fmaxf(gap_m, -overlap_on_m(a, b, axes[k], half_m));
  return gap_m;
}

// The circle bounds above; squared, so no sqrtf.
struct CentreBounds {
  float apart_above_m2;     // d^2 beyond this: disjoint (circumscribed circles apart)
  float overlap_below_m2;   // d^2 below this: overlapping (inscribed circles deep in)
};

CentreBounds centre_bounds(float block_size_m) {
  const float deep_m = block_size_m - 2.0f * kCollisionTolerance_m;
  return CentreBounds{2.0f * block_size_m * block_size_m, deep_m > 0.0f ? deep_m * deep_m : 0.0f};
}

bool pair_overlaps(const Square& a, const Square& b, const CentreBounds& bounds, float half_m) {
  const Vec2 d{b.centre.x - a.centre.x, b.centre.y - a.centre.y};
  const float d2_m2 = dot(d, d);
  if (d2_m2 > bounds.apart_above_m2) return false;
  if (d2_m2 < bounds.overlap_below_m2) return true;
  return squares_overlap(a, b, half_m);
}

constexpr float kSqrt2 = 1.41421356f;

// Pairs (1,3), (1,4), (2,4) as 0-based indices; adjacent pairs share a hinge
// and the hinge range 0..pi keeps them side by side.
const uint8_t kPairs[kCollisionPairs][2] = {{0, 2}, {0, 3}, {1, 3}};

void squares_of(const ChainPoses& chain, Square sq[kBlockCount]) {
  for (uint8_t i = 0; i < kBlockCount; ++i) sq[i] = square_of(chain.pose[i], kin::turn_of(chain, i));
}

// The four blocks' squares for a shape, after the shape and geometry checks
// every query by angles makes first.
Status squares_at(const Geometry& geom, const float theta_rad[kHingeCount], Square sq[kBlockCount]) {
  Status status = kin::check_shape(geom, theta_rad);
  if (status == Status::kOk) status = check_geometry(geom);
  if (status != Status::kOk) return status;
  kin::Chain chain;
  kin::walk_chain(geom, theta_rad, &chain);
  squares_of(chain, sq);
  return Status::kOk;
}

// Centres farther apart than this keep a gap of at least need_m (> 0) on one of
// a's own axes: the centres are at least d / sqrt 2 apart along one of them, a's
// shadow there is a / 2 and b's at most a / sqrt 2 each side. Squared.
float apart_for_gap_m2(float block_size_m, float need_m) {
  const float d_m = kSqrt2 * need_m + (0.5f * kSqrt2 + 1.0f) * block_size_m;
  return d_m * d_m;
}

}  // namespace

Status pair_gaps(const Geometry& geom, const float theta_rad[kHingeCount], float out_m[kCollisionPairs]) {
  Square sq[kBlockCount];
  const Status status = squares_at(geom, theta_rad, sq);
  if (status != Status::kOk) return status;
  for (uint8_t k = 0; k < kCollisionPairs; ++k) {
    out_m[k] = squares_gap_m(sq[kPairs[k][0]], sq[kPairs[k][1]], 0.5f * geom.block_size_m);
  }
  return Status::kOk;
}

Status too_close(const Geometry& geom, const float theta_rad[kHingeCount], float clearance_m, uint8_t exempt_mask,
                 bool* out) {
  Square sq[kBlockCount];
  const Status status = squares_at(geom, theta_rad, sq);
  if (status != Status::kOk) return status;
  const float half_m = 0.5f * geom.block_size_m;
  const CentreBounds overlap = centre_bounds(geom.block_size_m);
  const float need_m = clearance_m - kCollisionTolerance_m;
  const float apart_m2 = need_m > 0.0f ? apart_for_gap_m2(geom.block_size_m, need_m) : overlap.apart_above_m2;
  bool hit = false;
  for (uint8_t k = 0; k < kCollisionPairs && !hit; ++k) {
    const Square& a = sq[kPairs[k][0]];
    const Square& b = sq[kPairs[k][1]];
    if ((exempt_mask >> k) & 1u || need_m <= -kCollisionTolerance_m) {
      hit = pair_overlaps(a, b, overlap, half_m);  // overlap only: bit for bit collides()
      continue;
    }
    const Vec2 d{b.centre.x - a.centre.x, b.centre.y - a.centre.y};
    const float d2_m2 = dot(d, d);
    if (d2_m2 > apart_m2) continue;
    hit = d2_m2 < overlap.overlap_below_m2 || squares_gap_m(a, b, half_m) < need_m;
  }
  *out = hit;
  return Status::kOk;
}

Status collides(const Geometry& geom, const float theta_rad[kHingeCount], bool* out) {
  const Status status = kin::check_shape(geom, theta_rad);
  if (status != Status::kOk) return status;
  kin::Chain chain;
  kin::walk_chain(geom, theta_rad, &chain);
  return collides(geom, chain, out);
}

Status collides(const Geometry& geom, const ChainPoses& chain, bool* out) {
  const Status status = check_geometry(geom);
  if (status != Status::kOk) return status;
  Square sq[kBlockCount];
  squares_of(chain, sq);
  const float half_m = 0.5f * geom.block_size_m;
  const CentreBounds bounds = centre_bounds(geom.block_size_m);
  bool hit = false;
  for (uint8_t k = 0; k < kCollisionPairs && !hit; ++k) {
    hit = pair_overlaps(sq[kPairs[k][0]], sq[kPairs[k][1]], bounds, half_m);
  }
  *out = hit;
  return Status::kOk;
}

}  // namespace htetro
