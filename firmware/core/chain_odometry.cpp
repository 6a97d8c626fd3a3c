// Least squares over the chain. See chain_odometry.h.
#include "chain_odometry.h"

#include <string.h>

namespace htetro {
namespace {

constexpr uint8_t kN = kChainUnknowns;
constexpr uint8_t kFirstTurn = 2;  // x[2] = w1; x[3 + j] = s_j rate_j
// Ridge on the hinge rates, relative to lambda: far below any observed
// entry (a lever arm of 0.1 m gives 0.01 m^2 + lambda), large enough to keep a
// hinge that no usable block sees from making the matrix singular.
constexpr float kRidgeShare = 1.0e-4f;

// Index of (row, col), col < row, in the packed unit lower triangle.
constexpr uint8_t lower_index(uint8_t row, uint8_t col) {
  return static_cast<uint8_t>(row * (row - 1) / 2 + col);
}

float side_times(int8_t side, float x) { return side < 0 ? -x : x; }

}  // namespace

void ChainTwistSolver::configure(const Geometry& geom) {
  for (uint8_t j = 0; j < kHingeCount; ++j) hinge_side_[j] = geom.hinge_side[j];
  lambda_m2_ = 2.0f * geom.wheel_distance_m * geom.wheel_distance_m;
  configured_ = check_geometry(geom) == Status::kOk;
  ready_ = false;
  pending_ = false;
}

void ChainTwistSolver::refresh(const Geometry& geom, const float theta_rad[kHingeCount], const ChainPoses* walked) {
  pending_ = false;
  prepare(geom, theta_rad, want_mask_, walked);
}

bool ChainTwistSolver::prepare(const Geometry& geom, const float theta_rad[kHingeCount], uint8_t usable_mask,
                               const ChainPoses* walked) {
  if (ready_ && usable_mask == key_mask_ && memcmp(key_theta_rad_, theta_rad, sizeof key_theta_rad_) == 0) {
    return true;
  }
  ChainPoses own;
  if (!configured_ || (walked == nullptr && chain_poses(geom, theta_rad, &own) != Status::kOk)) {
    ready_ = false;
    return false;
  }
  const ChainPoses& chain = walked != nullptr ? *walked : own;
  for (uint8_t i = 1; i < kBlockCount; ++i) {
    cx_m_[i - 1] = chain.pose[i].x_m;
    cy_m_[i - 1] = chain.pose[i].y_m;
    cos_[i - 1] = chain.cos_heading[i];
    sin_[i - 1] = chain.sin_heading[i];
  }
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    hx_m_[j] = chain.hinge_x_m[j];
    hy_m_[j] = chain.hinge_y_m[j];
  }
  factor(usable_mask);
  memcpy(key_theta_rad_, theta_rad, sizeof key_theta_rad_);
  key_mask_ = usable_mask;
  ready_ = true;
  return true;
}

void ChainTwistSolver::factor(uint8_t usable_mask) {
  // The normal matrix: its velocity rows are n I (n usable blocks, every one
  // carries u_1 once), so only the turn block t[4][4] (lower triangle) and
  // the couplings vx[k], vy[k] = sum of lever arms are built.
  constexpr uint8_t kT = kN - kFirstTurn;
  float t[kT][kT];
  float vx[kT];
  float vy[kT];
  memset(t, 0, sizeof t);
  memset(vx, 0, sizeof vx);
  memset(vy, 0, sizeof vy);
  float count = 0.0f;
  for (uint8_t i = 0; i < kBlockCount; ++i) {
    if ((usable_mask & (1u << i)) == 0) continue;
    count += 1.0f;
    // Lever arms z x (c_i - p_k) of the turns that carry block i: k = 0 (block
    // 1's own turn, pivot c_1 = 0) and 1 + j for the hinges j < i.
    float ax[kT];
    float ay[kT];
    const float cx = i == 0 ? 0.0f : cx_m_[i - 1];
    const float cy = i == 0 ? 0.0f : cy_m_[i - 1];
    for (uint8_t k = 0; k <= i; ++k) {
      ax[k] = k == 0 ? -cy : hy_m_[k - 1] - cy;
      ay[k] = k == 0 ? cx : cx - hx_m_[k - 1];
      vx[k] += ax[k];
      vy[k] += ay[k];
      for (uint8_t l = 0; l <= k; ++l) t[k][l] += ax[k] * ax[l] + ay[k] * ay[l] + lambda_m2_;
    }
  }
  const float ridge = kRidgeShare * lambda_m2_;
  for (uint8_t k = 1; k < kT; ++k) t[k][k] += ridge;
  // Eliminate the velocity: D0 = D1 = n, L[k][0] = vx[k] / n, L[k][1] = vy[k] / n,
  // and the turn block becomes its Schur complement t - (vx vx^T + vy vy^T) / n.
  const float inv_count = 1.0f / count;  // block 1 is usable: count >= 1
  inv_diag_[0] = inv_count;
  inv_diag_[1] = inv_count;
  lower_[lower_index(1, 0)] = 0.0f;
  for (uint8_t k = 0; k < kT; ++k) {
    const float lx = vx[k] * inv_count;
    const float ly = vy[k] * inv_count;
    lower_[lower_index(kFirstTurn + k, 0)] = lx;
    lower_[lower_index(kFirstTurn + k, 1)] = ly;
    for (uint8_t l = 0; l <= k; ++l) t[k][l] -= lx * vx[l] + ly * vy[l];
  }
  // LDL^T of the 4 x 4 Schur complement: w = L D (row by row), one reciprocal a pivot.
  float inv_d[kT];
  for (uint8_t r = 0; r < kT; ++r) {
    float w[kT];
    for (uint8_t c = 0; c < r; ++c) {
      float v = t[r][c];
      for (uint8_t k = 0; k < c; ++k) v -= w[k] * lower_[lower_index(kFirstTurn + c, kFirstTurn + k)];
      w[c] = v;
      lower_[lower_index(kFirstTurn + r, kFirstTurn + c)] = v * inv_d[c];
    }
    float d = t[r][r];
    for (uint8_t k = 0; k < r; ++k) d -= w[k] * lower_[lower_index(kFirstTurn + r, kFirstTurn + k)];
    inv_d[r] = d > 0.0f ? 1.0f / d : 0.0f;
    inv_diag_[kFirstTurn + r] = inv_d[r];
  }
}

bool ChainTwistSolver::solve(const float theta_rad[kHingeCount], const Twist2 block_twist[kBlockCount],
                             uint8_t usable_mask, ChainTwist* out) {
  if ((usable_mask & 1u) == 0) return false;
  const bool same_shape = memcmp(key_theta_rad_, theta_rad, sizeof key_theta_rad_) == 0;
  if (!ready_ || usable_mask != key_mask_ || !same_shape) {
    want_mask_ = usable_mask;
    pending_ = configured_;
  }
  if (!ready_ || usable_mask != key_mask_) return false;
  // The factor's own shape (every cycle the chain holds still) needs no
  // staleness check: three float subtractions and six compares saved.
  for (uint8_t j = 0; !same_shape && j < kHingeCount; ++j) {
    const float off = theta_rad[j] - key_theta_rad_[j];
    if (off > kStaleLimitRad || off < -kStaleLimitRad) return false;
  }
  // Right-hand side: sum over usable blocks of G_i^T W (u_i, w_i), each block's
  // velocity turned into frame 1. The turn rows are sums over the blocks past
  // their pivot p_k:  b_k = sum_{i >= k} (p_k,y - c_i,y) u_i,x + (c_i,x - p_k,x) u_i,y + lambda w_i
  //                       = p_k,y Ux + (-p_k,x) Uy + M + lambda W  over suffix sums of
  // u_x, u_y, m = c_x u_y - c_y u_x and w, from block 4 down.
  float b[kN];
  float sum_ux = 0.0f;
  float sum_uy = 0.0f;
  float sum_m = 0.0f;
  float sum_w = 0.0f;
  uint8_t observed = 0;
  for (int8_t i = kBlockCount - 1; i >= 0; --i) {
    if ((usable_mask & (1u << i)) != 0) {
      const Twist2& t = block_twist[i];
      if (i > 0) {
        const float ux = cos_[i - 1] * t.vx_m_s - sin_[i - 1] * t.vy_m_s;
        const float uy = sin_[i - 1] * t.vx_m_s + cos_[i - 1] * t.vy_m_s;
        sum_ux += ux;
        sum_uy += uy;
        sum_m += cx_m_[i - 1] * uy - cy_m_[i - 1] * ux;
        observed = static_cast<uint8_t>(observed | ((1u << i) - 1u));  // hinges 0..i-1
      } else {
        sum_ux += t.vx_m_s;  // block 1 sits at the origin: no moment
        sum_uy += t.vy_m_s;
      }
      sum_w += t.omega_rad_s;
    }
    const float spin = sum_m + lambda_m2_ * sum_w;
    b[kFirstTurn + i] = i == 0 ? spin : hy_m_[i - 1] * sum_ux - hx_m_[i - 1] * sum_uy + spin;
  }
  b[0] = sum_ux;
  b[1] = sum_uy;
  // L z = b, z /= D, L^T x = z.
  for (uint8_t r = kFirstTurn; r < kN; ++r) {  // row 1 has no term: L[1][0] = 0
    for (uint8_t c = 0; c < r; ++c) b[r] -= lower_[lower_index(r, c)] * b[c];
  }
  for (uint8_t r = 0; r < kN; ++r) b[r] *= inv_diag_[r];
  for (uint8_t r = kN - 1; r >= kFirstTurn; --r) {
    for (uint8_t c = 0; c < r; ++c) b[c] -= lower_[lower_index(r, c)] * b[r];
  }
  out->block1 = Twist2{b[0], b[1], b[2]};  // frame 1 is block 1's own frame
  for (uint8_t j = 0; j < kHingeCount; ++j) {
    out->hinge_rate_rad_s[j] = side_times(hinge_side_[j], b[kFirstTurn + 1 + j]);
  }
  out->observed_mask = static_cast<uint8_t>(observed & 0x7u);
  return true;
}

}  // namespace htetro
