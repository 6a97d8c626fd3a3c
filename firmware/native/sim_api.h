/* C API of the simulated robot board (the native back end of the digital twin).
 *
 * One hts_sim is one simulated Mega 2560 running one instance of the firmware core
 * (htetro::Firmware) on simulated time; several can live in one process. The peers on its
 * three UARTs (host, Roboclaw bus, hinge encoder bus) are outside: the caller reads the bytes
 * the firmware sent, with the time each finished on the wire, and writes bytes that arrive
 * paced at the port's baud rate. Python wraps this in htetro.sim.native_fut.
 *
 * Times are microseconds of simulated time as doubles (sub-microsecond byte pacing at high
 * baud rates); the clock starts at 0 when the board is created. Ports: 0 host, 1 Roboclaw,
 * 2 encoders. Functions taking a port return an error (negative) for a port >= 3.
 */
#ifndef HTETRO_SIM_API_H
#define HTETRO_SIM_API_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HTS_PORT_COUNT 3
#define HTS_DEFAULT_POLL_QUANTUM_US 25u

/* Reset causes, same numbers as htetro::ResetCause. */
#define HTS_RESET_POWER_ON 0
#define HTS_RESET_EXTERNAL 1
#define HTS_RESET_BROWN_OUT 2
#define HTS_RESET_WATCHDOG 3
#define HTS_RESET_SOFTWARE 4

typedef struct hts_sim hts_sim;

/* A powered-up board with a blank EEPROM, the firmware's setup() already run at t = 0.
 * poll_quantum_us is the simulated time one pass of the main loop takes (0 = default). */
hts_sim* hts_create(uint32_t poll_quantum_us);
void hts_destroy(hts_sim* sim);

double hts_now_us(const hts_sim* sim);

/* Runs Firmware::poll() pass after pass, the clock moving one quantum per pass, up to until_us.
 * Returns early, at the exact time, when a TX burst ends on any port (its last stop bit left the
 * wire and the firmware had nothing more queued), so a peer can answer in time. Returns the time
 * reached. A software reboot or a watchdog expiry inside resets the firmware on the spot. */
double hts_advance(hts_sim* sim, double until_us);

/* Bytes the firmware sent that finished on the wire by now and were not read yet: up to max of
 * them into data[], the finish time of each into done_us[] (may be NULL). Returns the count, or
 * -1 for a bad port. */
int64_t hts_read_tx(hts_sim* sim, uint8_t port, uint8_t* data, double* done_us, size_t max);

/* hts_read_tx for every port at once, in port order: ports[] (may be NULL) gets each byte's port.
 * Saves the caller one call per port on the simulator's hot path. */
int64_t hts_read_all(hts_sim* sim, uint8_t* data, double* done_us, uint8_t* ports, size_t max);

/* hts_advance then hts_read_all in one call: *count gets the number of bytes stored. */
double hts_advance_read(hts_sim* sim, double until_us, uint8_t* data, double* done_us, uint8_t* ports,
                        size_t max, int64_t* count);

/* The simulator's hot path in one call, times in seconds: hts_advance(until_s * 1e6), then every
 * port's unread TX bytes in port order, counts[p] (3 entries) of them for port p, the finish time of
 * each in done_s[] (the same doubles as hts_read_tx's done_us times 1e-6). Returns the time reached in
 * seconds. When the three counts add up to max, more may be waiting: read them with hts_read_all. */
double hts_advance_take(hts_sim* sim, double until_s, uint8_t* data, double* done_s, size_t max,
                        int64_t* counts);

/* Bit p set: port p has finished TX bytes not read yet (one call instead of three empty reads). */
uint32_t hts_tx_ready(const hts_sim* sim);

/* Bytes towards the firmware: the first starts on the wire at start_us (or when the line is free),
 * each takes 10 bit times at the port's present baud. Returns 0, -1 for a bad port, -2 when the
 * firmware has not enabled that UART (the bytes are lost, as on the board). */
int hts_write_rx(hts_sim* sim, uint8_t port, const uint8_t* data, size_t n, double start_us);

/* The baud rate the firmware set with begin() (0 before). */
uint32_t hts_baud(const hts_sim* sim, uint8_t port);
/* Bytes lost to a full RX ring on that port. */
uint32_t hts_rx_overruns(const hts_sim* sim, uint8_t port);

/* Resets the MCU with the given cause (HTS_RESET_*): the firmware starts again from setup(), the
 * UARTs are disabled until it enables them, the EEPROM keeps its contents. Returns 0 or -1 for an
 * unknown cause. */
int hts_reset(hts_sim* sim, uint8_t cause);
/* Cause of the last reset (HTS_RESET_*), and how many resets have happened since creation. */
uint8_t hts_reset_cause(const hts_sim* sim);
uint32_t hts_reset_count(const hts_sim* sim);

uint32_t hts_eeprom_size(const hts_sim* sim);
/* Copies min(max, size) EEPROM bytes into out; returns the count. */
size_t hts_eeprom_get(const hts_sim* sim, uint8_t* out, size_t max);
/* Overwrites the first n EEPROM bytes (n <= size), e.g. to load an image; returns 0 or -1. */
int hts_eeprom_set(hts_sim* sim, const uint8_t* data, size_t n);
/* EEPROM cell writes that changed a value (wear). */
uint32_t hts_eeprom_writes(const hts_sim* sim);

/* Diagnostics of the hinge encoder cross-check (hinge_check.h): out[0..2] each hinge's disagreement
 * (rad), out[3..5] the disagreement it may have now (rad); returns the distrusted mask. */
uint8_t hts_hinge_check(const hts_sim* sim, float* out);
/* The motors' lag as the fast controller estimates it (motor_lag.h): out[0] the persistence per cycle,
   out[1] the disturbance counter's engagement (0..1), out[2] its gain this cycle; returns the fits taken. */
uint32_t hts_motor_lag(const hts_sim* sim, float* out);

#ifdef __cplusplus
}
#endif

#endif /* HTETRO_SIM_API_H */
