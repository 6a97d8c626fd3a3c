/* C API of the simavr harness: the real firmware.elf on an emulated ATmega2560.
 *
 * One htsa is one simulated Mega 2560 (libsimavr core "atmega2560") running an AVR ELF. It is
 * the second back end of the digital twin's "firmware under test" interface: the caller (Python,
 * htetro.sim.avr_fut) exchanges bytes with UART0/1/2 and advances simulated time. Python loads
 * this as libhtetro_simavr.so.
 *
 * Time is counted in CPU cycles from the moment the board was created (monotonic across resets,
 * although simavr itself restarts its cycle counter at a reset). Ports: 0 host, 1 Roboclaw bus,
 * 2 hinge encoder bus (UART0, UART1, UART2). Bytes take 10 bit times on the wire (8N1) at the
 * baud the firmware programmed into UBRRn/U2Xn. Everything is deterministic: no wall clock.
 */
#ifndef HTETRO_SIMAVR_HARNESS_H
#define HTETRO_SIMAVR_HARNESS_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define HTSA_PORT_COUNT 3
#define HTSA_DEFAULT_HZ 16000000u

/* Reset causes, same numbers as htetro::ResetCause. */
#define HTSA_RESET_POWER_ON 0
#define HTSA_RESET_EXTERNAL 1
#define HTSA_RESET_BROWN_OUT 2
#define HTSA_RESET_WATCHDOG 3

/* htsa_advance() results. */
#define HTSA_REACHED 0       /* ran up to until */
#define HTSA_TX_IDLE 1       /* stopped early: a TX burst ended on a port (see htsa_advance) */
#define HTSA_ERR_CRASHED -1  /* simavr stopped the core: illegal opcode, jump out of flash, ... */
#define HTSA_ERR_DONE -2     /* the firmware slept with interrupts off: it can never wake up */
#define HTSA_ERR_STOPPED -3  /* the core is in another non-running state */

typedef struct htsa htsa;

/* Loads the ELF into a fresh atmega2560 at freq_hz (0 = 16 MHz), EEPROM from the ELF's .eeprom
 * section or erased (0xFF). UART stdio logging and poll-sleeping are switched off. Returns NULL
 * and a message in err[] when the file cannot be loaded. */
htsa* htsa_open(const char* elf_path, uint32_t freq_hz, char* err, size_t err_len);
void htsa_close(htsa* h);
/* elf_path may be NULL: the flash is then erased (0xFF), as on a chip fresh from the factory. */

/* Puts a bootloader image (e.g. the Arduino Mega's stk500v2) at byte address addr, inside the
 * 8 KB boot section at the top of flash (0x3E000..), and programs BOOTRST: every reset, the
 * watchdog's too, starts it, and it starts the application (flash address 0) itself. Then a
 * power-on reset. Returns 0, or -1 when the image does not lie in the boot section. The
 * bootloader writes the flash with SPM, as on the chip. */
int htsa_load_bootloader(htsa* h, uint32_t addr, const uint8_t* image, size_t n);
uint32_t htsa_bootloader_pc(const htsa* h); /* its byte address, 0 without one */
/* Flash bytes at a byte address; 0 or -1 out of range. */
int htsa_flash_read(const htsa* h, uint32_t addr, uint8_t* out, size_t n);

uint64_t htsa_now(const htsa* h);
uint32_t htsa_frequency(const htsa* h);

/* Runs the core up to cycle until. Returns HTSA_TX_IDLE early, at the exact cycle the last stop
 * bit of a TX burst left the wire on some port (the firmware has nothing more queued: its
 * data-register-empty interrupt is off), so a peer can answer in time;
 * HTSA_REACHED at until; a negative HTSA_ERR_* when the core died (htsa_error() says why). The
 * cycle reached is stored in *reached. */
int htsa_advance(htsa* h, uint64_t until, uint64_t* reached);

/* Bytes the firmware sent whose stop bit has left the wire by now and were not read yet: up to
 * max of them into data[], the finish cycle of each into done[] (may be NULL). Returns the count
 * or -1 for a bad port. */
int64_t htsa_read_tx(htsa* h, uint8_t port, uint8_t* data, uint64_t* done, size_t max);

/* Bytes towards the firmware: the first starts on the wire at cycle start (or when the line is
 * free, never before now), each takes 10 bit times at the port's present baud and is handed to
 * the UART when its stop bit arrives. While the UART signals XOFF (simavr's receive FIFO full)
 * bytes wait in the harness, none is lost. Returns 0, -1 for a bad port, -2 when the UART's
 * receiver is off (the bytes are lost, as on the board), -3 out of memory. */
int htsa_write_rx(htsa* h, uint8_t port, const uint8_t* data, size_t n, uint64_t start);

/* Baud the firmware programmed (F / (8 or 16 * (UBRR + 1))), 0 while the UART is off. */
uint32_t htsa_baud(const htsa* h, uint8_t port);
/* Cycles one 10-bit byte takes on the wire at the present setting (0 while off). */
uint32_t htsa_byte_cycles(const htsa* h, uint8_t port);

/* Counters per port: 0 bytes lost because the receiver was off, 1 bytes that arrived while two
 * earlier ones were still unread (the 2560's two-byte receive FIFO would have overrun: simavr's
 * FIFO is deeper, so this is what shows that the ISRs keep up), 2 bytes held back by XOFF,
 * 3 bytes sent, 4 bytes received by the UART. */
#define HTSA_STAT_RX_DROPPED_OFF 0
#define HTSA_STAT_RX_HW_OVERRUN 1
#define HTSA_STAT_RX_XOFF_HELD 2
#define HTSA_STAT_TX_BYTES 3
#define HTSA_STAT_RX_BYTES 4
uint64_t htsa_stat(const htsa* h, uint8_t port, uint8_t which);

/* Resets the MCU as the given cause would (HTSA_RESET_*): I/O registers to their reset values,
 * MCUSR showing the cause, EEPROM kept, SRAM kept except for power-on and brown-out (cleared).
 * A watchdog reset leaves the watchdog running at 16 ms, as the chip does. Returns 0 or -1. */
int htsa_reset(htsa* h, uint8_t cause);
/* Cause of the last reset (HTSA_RESET_*), how many resets so far, how many of them the
 * simulated watchdog made on its own. */
uint8_t htsa_reset_cause(const htsa* h);
uint32_t htsa_reset_count(const htsa* h);
uint32_t htsa_watchdog_resets(const htsa* h);

uint32_t htsa_eeprom_size(const htsa* h);
size_t htsa_eeprom_get(const htsa* h, uint8_t* out, size_t max);
int htsa_eeprom_set(htsa* h, const uint8_t* data, size_t n);

/* Data space (registers, I/O, SRAM) read for measurements; returns 0 or -1 out of range. */
int htsa_data_read(const htsa* h, uint32_t addr, uint8_t* out, size_t n);
uint32_t htsa_ramend(const htsa* h);
uint32_t htsa_pc(const htsa* h);   /* byte address */
uint16_t htsa_sp(const htsa* h);
/* Lowest stack pointer seen since the last reset (deepest stack use), or since this was
 * cleared with htsa_sp_min_clear(). */
uint16_t htsa_sp_min(const htsa* h);
void htsa_sp_min_clear(htsa* h);
int htsa_state(const htsa* h);     /* simavr cpu_* state */
const char* htsa_error(const htsa* h);

/* Simulates a main loop that hangs: once the core is in the main line (interrupts enabled, no
 * ISR running) the PC is moved to loop_pc, which must hold a jump to itself (e.g. avr-libc's
 * __stop_program). ISRs keep running; nothing feeds the watchdog any more. Returns 0, -1 if no
 * such point came within 100000 instructions, or a negative HTSA_ERR_*. */
int htsa_hang_main_loop(htsa* h, uint32_t loop_pc);

/* Function profiler: counts the cycles of every call of the function starting at byte address
 * pc (interrupts taken inside included, recursion not supported). Returns a slot or -1 when all
 * HTSA_PROFILE_SLOTS are used. htsa_profile_take moves the completed calls since the last take
 * (start cycle, duration) out, oldest first, up to max of them; returns the count, -1 for a bad
 * slot, -2 when a record could not be stored (out of memory). No call is ever dropped: the
 * record buffers grow as needed (16 bytes a call), so a run of any length is measured exactly.
 * htsa_profile_calls counts all calls since the slot was added. */
#define HTSA_PROFILE_SLOTS 32
#define HTSA_PROFILE_INITIAL 65536
int htsa_profile_add(htsa* h, uint32_t pc);
int64_t htsa_profile_take(htsa* h, int slot, uint64_t* start, uint64_t* cycles, size_t max);
uint64_t htsa_profile_calls(const htsa* h, int slot);

#ifdef __cplusplus
}
#endif

#endif /* HTETRO_SIMAVR_HARNESS_H */
