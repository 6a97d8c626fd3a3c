/* C API of the twin's exchange loop in C++: one simulated board (hts_sim) with its two buses' peers
 * (8 Roboclaws, 3 Modbus hinge encoders; twin_buses.h) on one clock. The plant and the host stay in
 * Python (htetro.sim.world): hts_twin_run() runs the firmware and both buses up to the next plant step
 * or until the firmware sent bytes on its USB port, whichever comes first; the plant step reads the
 * motor speeds and gives back the hinge angles.
 *
 * It does what the Python world does with the reference emulators (host/htetro/sim/world.py), call
 * for call on the board: the same hts_advance_take() targets, the same replies at the same times, so
 * both give the same bytes for a seed. Times are seconds of simulated time as doubles.
 */
#ifndef HTETRO_TWIN_API_H
#define HTETRO_TWIN_API_H

#include <stddef.h>
#include <stdint.h>

#include "sim_api.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Entries of the configuration array of hts_twin_create (doubles; integers are exact in them). */
enum {
  HTS_TWIN_RC_FIRST_ADDRESS = 0,
  HTS_TWIN_RC_COUNT,
  HTS_TWIN_RC_BAUD,               /* the rate the controllers listen at */
  HTS_TWIN_RC_REPLY_LATENCY_S,
  HTS_TWIN_RC_GAP_DISCARD_S,
  HTS_TWIN_RC_TOP_QPPS,
  HTS_TWIN_RC_ACCEL_QPPS_S2,
  HTS_TWIN_RC_NOISE_QPPS,
  HTS_TWIN_RC_TIME_CONSTANT_S,
  HTS_TWIN_RC_BATTERY_V,
  HTS_TWIN_ENC_BAUD,
  HTS_TWIN_ENC_ADDRESS_0,
  HTS_TWIN_ENC_ADDRESS_1,
  HTS_TWIN_ENC_ADDRESS_2,
  HTS_TWIN_ENC_REGISTER,
  HTS_TWIN_ENC_COUNTS_PER_REV,
  HTS_TWIN_ENC_RESOLUTION_DEG,
  HTS_TWIN_ENC_ZERO_0,
  HTS_TWIN_ENC_ZERO_1,
  HTS_TWIN_ENC_ZERO_2,
  HTS_TWIN_ENC_DIRECTION_0,
  HTS_TWIN_ENC_DIRECTION_1,
  HTS_TWIN_ENC_DIRECTION_2,
  HTS_TWIN_ENC_REPLY_LATENCY_S,
  HTS_TWIN_RC_BATTERY_DRAIN_V_PER_S, /* the health model of roboclaw.py, plant keys of these names */
  HTS_TWIN_RC_ERROR_ADDRESS,
  HTS_TWIN_RC_ERROR_BITS,
  HTS_TWIN_RC_ERROR_AT_S,
  HTS_TWIN_RC_STALL_INDEX,          /* controller * 2 + channel of wheel_stall's motor, -1 none */
  HTS_TWIN_RC_STALL_AT_S,
  HTS_TWIN_RC_FREE_CURRENT_A,
  HTS_TWIN_RC_STALL_CURRENT_A,
  HTS_TWIN_RC_AMBIENT_C,
  HTS_TWIN_RC_HEAT_C_PER_A2,
  HTS_TWIN_RC_THERMAL_TAU_S,
  HTS_TWIN_RC_ISPEED_STEP_QPPS,     /* command 79's quantum (0: the speed rounded to a count) */
  HTS_TWIN_CONFIG_COUNT
};

/* Why hts_twin_run returned. */
#define HTS_TWIN_DONE 0   /* until_s reached */
#define HTS_TWIN_PLANT 1  /* the plant step at next_plant_s is due */
#define HTS_TWIN_HOST 2   /* the firmware sent bytes on its USB port (in host_data) */
#define HTS_TWIN_STUCK 3  /* until_s is within the board's clock resolution */

#define HTS_TWIN_HOST_BATCH 256  /* USB bytes held back at most, waiting for a frame delimiter */

typedef struct hts_twin hts_twin;

/* The peers of sim's buses; sim stays owned by the caller and must outlive the twin. version is the
 * Roboclaw's version string. capture: record every bus byte (hts_twin_capture_take). NULL on a bad
 * configuration (count != HTS_TWIN_CONFIG_COUNT). */
hts_twin* hts_twin_create(hts_sim* sim, const double* config, size_t count, const char* version, int capture);
void hts_twin_destroy(hts_twin* twin);

/* One call of the hot loop, in and out through one struct (a ctypes call's cost grows with its
 * argument count, and this one runs a hundred times per simulated second). */
typedef struct {
  double until_s;          /* in: run_until's target */
  double next_plant_s;     /* in: when the next plant step is due */
  double theta_rad[3];     /* in: the hinges' true angles, what the encoders read */
  uint8_t* host_data;      /* in: room for host_max bytes the firmware sends on its USB port */
  double* host_times_s;    /* in: their finish times */
  int64_t host_max;
  int64_t whole_frames;    /* in: 1 = return for USB bytes only once they hold a frame delimiter (0) or
                              fill HTS_TWIN_HOST_BATCH: for a host that acts on whole frames only */
  int64_t host_count;      /* out: USB bytes since the call began (more than host_max are dropped) */
  double now_s;            /* out: the time reached */
} hts_twin_io;

/* Runs the board and both buses towards min(until_s, next_plant_s); returns HTS_TWIN_* (why it
 * stopped). */
int hts_twin_run(hts_twin* twin, hts_twin_io* io);

/* Start of a plant step at t_s: the buses' baud check, the Roboclaws' failsafe timeouts. Returns 1 when
 * a motor is commanded or turning (then call hts_twin_motor_step), else 0. */
int hts_twin_motor_prepare(hts_twin* twin, double t_s);
/* The Roboclaws' velocity loops over dt_s; noise: roboclaw count * 2 speed-noise values (qpps) or NULL. */
void hts_twin_motor_step(hts_twin* twin, double dt_s, const double* noise);

/* The motors' speeds and encoder counts, [controller][channel] (8 * 2 doubles, writable). */
double* hts_twin_speeds(hts_twin* twin);
double* hts_twin_counts(hts_twin* twin);

/* Fault injection: bit i = Roboclaw i (address first + i) / encoder of hinge i does not answer. */
void hts_twin_set_silent(hts_twin* twin, uint32_t roboclaw_mask, uint32_t encoder_mask);

/* Counters: 0 Roboclaw bad packets, 1 Roboclaw good packets, 2 encoder good requests,
 * 3 encoder bad frames, 4 Roboclaw baud mismatch, 5 encoder baud mismatch, 6 control cycles seen on
 * the Roboclaw bus (command 37 rounds). */
uint32_t hts_twin_counter(const hts_twin* twin, int which);

/* Recorded bus bytes since the last take, in the order the Python world records them: time, port,
 * direction (0 from the firmware, 1 towards it), byte. Returns the count (at most max). */
int64_t hts_twin_capture_take(hts_twin* twin, double* t_s, uint8_t* port, uint8_t* direction, uint8_t* data,
                              size_t max);

/* The plant's least-squares fit matrix A (16 x 6, row-major into out[96]) in block 1's frame for hinge
 * angles theta_rad: rim speed of each wheel = A (x_dot, y_dot, psi_dot, theta_dot[3]). The same
 * arithmetic as host/htetro/sim/plant.py _chain_lists() + _constraint_flat(), so the same doubles. */
void hts_plant_fit_matrix(double block_size_m, double wheel_dist_m, const int32_t* hinge_sides,
                          const double* theta_rad, double* out);

/* Block centres (n x 4 x 2 into centres) of n chain states, block 1 at poses[k] = (x, y, psi) with
 * hinge angles thetas[k]: plant.py _chain_lists(), the same doubles, for the trace of a whole run. */
void hts_plant_centres(double block_size_m, const int32_t* hinge_sides, const double* poses,
                       const double* thetas, size_t n, double* centres);

#ifdef __cplusplus
}
#endif

#endif /* HTETRO_TWIN_API_H */
