// Least squares over the whole chain: block 1's twist and the three hinge
// rates from the measured twists of the four blocks (each block's from its own
// four wheels, the inverse BKM of odometry.h).
//
// Why per block first: a block's four wheel equations (docs/model.md, eq. 7) have
// M^T M = diag(2, 2, 4 L^2), the same for every block and, translation being
// isotropic, in every frame. The least squares over all 16 wheel equations is
// therefore the least squares over the four block twists with the weight
// diag(1, 1, lambda), lambda = 2 L^2, both expressed in frame 1: 4 x 3
// equations instead of 16, exactly the same minimiser.
//
// Unknowns x = (u1x, u1y, w1, s1 rate1, s2 rate2, s3 rate3), block 1's
// velocity and turn rate in frame 1 and the hinges' turn rates with their
// sides. Block i moves, in frame 1, as
//   u_i = u_1 + sum_k x_k z x (c_i - p_k),   w_i = sum_k x_k
// over k = the turn of block 1 (pivot p = c_1 = 0) and the hinges j < i
// (pivot p = h_j): the rigid-body rule plus the RKM, superposed (docs/model.md).
//
// Cost: the normal matrix (6 x 6) depends only on the shape and on which
// blocks are usable. Its velocity rows are n I (n usable blocks), so it is
// factored as the 4 x 4 Schur complement of the turns (LDL^T, one reciprocal
// a pivot). The chain walk and the factor run outside the control cycle
// (refresh(), from the firmware's spare time between cycles, whenever the
// shape read differs from the one factored); the cycle itself only builds the
// right-hand side and runs two triangular solves on the factor in hand, at
// most a cycle old (a hinge moves a few degrees in a cycle at the most; past
// kStaleLimitRad the fit is skipped until the refresh).
//
// A block with a wheel that is not driven, stale or on a missing controller is
// left out (its twist cannot be told from slip). A hinge no usable block
// downstream of it sees is not observed: a small ridge on the hinge rates keeps
// the matrix invertible and pulls such a rate to 0; `observed_mask` says which.
// Block 1 must be usable: without it its twist cannot be told apart from hinge
// 1's rate (blocks 2..4 see only their sum).
#pragma once

#include <stdint.h>

#include "kinematics.h"

namespace htetro {

constexpr uint8_t kChainUnknowns = 6;

struct ChainTwist {
  Twist2 block1;                          // block 1's twist in its own frame (= frame 1)
  float hinge_rate_rad_s[kHingeCount];    // d theta_j / dt
  uint8_t observed_mask;                  // bit j: hinge j's rate is measured (a usable block past it)
};

class ChainTwistSolver {
 public:
  void configure(const Geometry& geom);
  // block_twist[i]: block i's measured twist in its own frame; bit i of
  // usable_mask: that twist may be used. False (out untouched) when block 1 is
  // not usable, or no factor for these blocks and (nearly) this shape is in
  // hand yet; a refresh is then pending.
  bool solve(const float theta_rad[kHingeCount], const Twist2 block_twist[kBlockCount],
             uint8_t usable_mask, ChainTwist* out);
  // The shape or the usable blocks changed since the factor was made.
  bool refresh_pending() const { return pending_; }
  // Walk the chain and factor for the shape read now and the blocks solve()
  // last saw (~4 ms on the Mega); geom as configure() had it.
  // `walked`, when not null, is the chain already walked at exactly theta_rad
  // (the controller's, chain_poses() of the same geometry): not walked again.
  void refresh(const Geometry& geom, const float theta_rad[kHingeCount], const ChainPoses* walked = nullptr);
  // The same, at once, for the given shape and blocks (tests, start-up).
  bool prepare(const Geometry& geom, const float theta_rad[kHingeCount], uint8_t usable_mask,
               const ChainPoses* walked = nullptr);

  static constexpr float kStaleLimitRad = 0.2f;  // factor at most this far (any hinge) from the shape read

 private:
  void factor(uint8_t usable_mask);

  int8_t hinge_side_[kHingeCount] = {1, 1, 1};
  float lambda_m2_ = 0.0f;  // 2 L^2: weight of a block's turn rate against its velocity
  bool configured_ = false;
  // Cache key: the angles' bits and the mask the factor was made for.
  float key_theta_rad_[kHingeCount] = {0.0f, 0.0f, 0.0f};
  uint8_t key_mask_ = 0;
  bool ready_ = false;
  uint8_t want_mask_ = 0;   // the blocks the next refresh() factors for
  bool pending_ = false;
  // The walked chain (frame 1): centres and headings of blocks 2..4 (index
  // i - 1; block 1 is the origin, heading 0), the hinge points.
  float cx_m_[kBlockCount - 1] = {};
  float cy_m_[kBlockCount - 1] = {};
  float cos_[kBlockCount - 1] = {};
  float sin_[kBlockCount - 1] = {};
  float hx_m_[kHingeCount] = {};
  float hy_m_[kHingeCount] = {};
  // LDL^T of the normal matrix: unit lower triangle by rows (15) and 1 / D (6).
  float lower_[kChainUnknowns * (kChainUnknowns - 1) / 2] = {};
  float inv_diag_[kChainUnknowns] = {};
};

}  // namespace htetro
