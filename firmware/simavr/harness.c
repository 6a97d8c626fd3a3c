/* simavr harness: runs firmware.elf on an emulated ATmega2560 for the digital twin.
 *
 * What simavr 1.6 does on its own, and what this file adds or corrects (each is a place where
 * the emulated chip would otherwise differ from the real one in a way the twin would notice):
 *  - Frame length. simavr counts a parity bit in every UART frame even with parity off (11 bits
 *    for 8N1). The harness recomputes the byte time from UBRRn, U2Xn and UCSRnC (start, data,
 *    parity only if enabled, stop) and writes it back into the UART, so both the TX pump and
 *    the RX side run at the 10 bits of 8N1.
 *  - RX timing. The harness holds each byte until its stop bit has arrived, then raises it into
 *    simavr's receive FIFO. If that FIFO was empty it flags RXC at once (simavr would otherwise
 *    add one more byte time). simavr's FIFO is 64 deep where the chip's is 2; a byte raised while
 *    two earlier ones are unread is counted as an overrun the real chip would have had
 *    (HTSA_STAT_RX_HW_OVERRUN), so a firmware that relies on the deep FIFO is caught.
 *  - Flow control. The UART's XOFF IRQ (FIFO full) stops the harness raising bytes; they wait in
 *    the harness until XON (FIFO drained) and none is lost.
 *  - TX timing. The output IRQ fires when the firmware writes UDRn. simavr has no TX double
 *    buffer (UDRE comes back only when a byte's slot ends), so a byte written within half a byte
 *    time of the previous one's end is one the chip would have had buffered: it goes on the wire
 *    back to back. The peer gets each byte with the cycle its stop bit left the wire.
 *  - Console. The UART stdio flag (logs lines, mangles non-printable bytes) and the poll-sleep
 *    flag (calls usleep() when the firmware polls UCSRnA) are cleared, and the core's sleep hook
 *    never sleeps in wall-clock time: runs are deterministic and as fast as the host allows.
 *  - Time. simavr restarts avr->cycle at every reset; the harness keeps a monotonic count.
 *  - Watchdog. simavr 1.6 resets the core when the WDT expires with WDE set and WDIE clear,
 *    sets WDRF in MCUSR and leaves the watchdog running at its shortest period, as the chip
 *    does. The harness only notices (reset hook) and counts it.
 */
#include "harness.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <simavr/avr_eeprom.h>
#include <simavr/avr_uart.h>
#include <simavr/avr_watchdog.h>
#include <simavr/sim_avr.h>
#include <simavr/sim_elf.h>
#include <simavr/sim_interrupts.h>
#include <simavr/sim_io.h>
#include <simavr/sim_irq.h>
#include <simavr/sim_regbit.h>
#include <simavr/sim_cycle_timers.h>

/* Accessors of the UART receive FIFO declared in avr_uart.h (static inline, header-only). */
DEFINE_FIFO(uint16_t, uart_fifo);

/* ATmega2560 data-space addresses (datasheet register summary). */
enum {
  kAddrMcusr = 0x54,
  kAddrSpl = 0x5D,
  kAddrSph = 0x5E,
  kFirstSram = 0x200,
};
/* BOOTSZ = 00, as the Mega 2560 ships: a 4 K-word (8 KB) boot section at the top of flash. */
static const uint32_t kBootSectionStart = 0x3E000;
static const uint16_t kUartBase[HTSA_PORT_COUNT] = {0xC0, 0xC8, 0xD0};
enum { kUcsrA = 0, kUcsrB = 1, kUcsrC = 2, kUbrrL = 4, kUbrrH = 5 };
enum { kBitU2x = 1, kBitUcsz2 = 2, kBitTxen = 3, kBitRxen = 4, kBitUdrie = 5, kBitUsbs = 3, kBitUpm1 = 5 };
enum { kHwRxFifoBytes = 2 };  /* the chip's receive buffer: two bytes in UDRn */

typedef struct timed_byte {
  uint64_t cycle; /* TX: stop bit left the wire; RX: stop bit arrives */
  uint8_t value;
  uint8_t held;   /* RX: already counted as held back by XOFF */
} timed_byte;

typedef struct byte_queue {
  timed_byte* items;
  size_t head, tail, cap; /* items[head..tail) */
} byte_queue;

struct htsa;

typedef struct port_state {
  struct htsa* h;
  int index;
  avr_uart_t* uart;
  uint16_t base;
  byte_queue tx;         /* sent, waiting for read_tx */
  uint64_t tx_line_free; /* wire end of the last byte sent */
  int tx_burst_open;     /* bytes went out since the last idle report */
  uint64_t tx_recheck;   /* next cycle to look for idle when the driver still had UDRIE on */
  byte_queue rx;         /* on the wire towards the firmware */
  uint64_t rx_line_free; /* wire end of the last byte queued */
  int xoff;
  uint64_t stats[5];
} port_state;

typedef struct profile_slot {
  uint32_t pc;
  int used;
  int in_call;
  uint16_t entry_sp;
  uint32_t return_pc; /* byte address the call returns to (read from the stack at entry) */
  uint64_t start;
  uint64_t calls;
  uint64_t* starts;
  uint64_t* durations;
  size_t capacity; /* records the buffers hold; they grow, so no call is ever lost */
  size_t head;     /* first record not taken yet */
  size_t count;    /* records stored, taken ones included until the buffer is emptied */
  int oom;         /* a record could not be stored (out of memory): take reports it */
} profile_slot;

struct htsa {
  avr_t* avr;
  uint64_t cycle_base;
  uint64_t cycle_at_reset;
  int reset_seen;
  int stop_inner; /* XON arrived or a byte was sent: re-evaluate the schedule */
  int sp_split;   /* SPH written, SPL not yet: SP holds a half-updated value */
  void (*core_reset)(avr_t*);
  avr_watchdog_t* wdt;
  avr_eeprom_t* eeprom;
  port_state ports[HTSA_PORT_COUNT];
  uint8_t reset_cause;
  uint8_t next_reset_cause; /* set by htsa_reset, otherwise a reset is the watchdog's */
  int explicit_reset;
  uint32_t reset_count;
  uint32_t watchdog_resets;
  uint16_t sp_min;
  uint32_t bootloader_pc; /* 0: none, the reset vector is 0 */
  int profiles_active; /* slots in use: always the first ones, none is ever freed */
  profile_slot profiles[HTSA_PROFILE_SLOTS];
  char error[512];
};

static char g_last_log[256];

static void quiet_logger(avr_t* avr, const int level, const char* format, va_list ap) {
  (void)avr;
  if (level <= LOG_WARNING) vsnprintf(g_last_log, sizeof g_last_log, format, ap);
  if (getenv("HTSA_LOG")) {
    va_list copy;
    va_copy(copy, ap);
    vfprintf(stderr, format, copy);
    va_end(copy);
  }
}

/* ---- small queue of timed bytes ---- */

static int queue_push(byte_queue* q, uint64_t cycle, uint8_t value) {
  if (q->head > 0 && q->tail == q->cap) { /* compact before growing */
    memmove(q->items, q->items + q->head, (q->tail - q->head) * sizeof *q->items);
    q->tail -= q->head;
    q->head = 0;
  }
  if (q->tail == q->cap) {
    size_t cap = q->cap ? q->cap * 2 : 256;
    timed_byte* items = realloc(q->items, cap * sizeof *items);
    if (!items) return -1;
    q->items = items;
    q->cap = cap;
  }
  q->items[q->tail].cycle = cycle;
  q->items[q->tail].value = value;
  q->items[q->tail].held = 0;
  q->tail++;
  return 0;
}

static int queue_empty(const byte_queue* q) { return q->head == q->tail; }
static timed_byte* queue_front(byte_queue* q) { return &q->items[q->head]; }
static void queue_pop(byte_queue* q) {
  q->head++;
  if (q->head == q->tail) q->head = q->tail = 0;
}

/* ---- time ---- */

uint64_t htsa_now(const htsa* h) { return h->cycle_base + h->avr->cycle; }
uint32_t htsa_frequency(const htsa* h) { return h->avr->frequency; }

/* ---- UART line settings, read from the registers the firmware wrote ---- */

static uint8_t reg(const htsa* h, const port_state* p, int off) { return h->avr->data[p->base + off]; }

static int port_rx_on(const htsa* h, const port_state* p) { return (reg(h, p, kUcsrB) >> kBitRxen) & 1; }
static int port_tx_on(const htsa* h, const port_state* p) { return (reg(h, p, kUcsrB) >> kBitTxen) & 1; }

static uint32_t bit_cycles(const htsa* h, const port_state* p) {
  uint32_t ubrr = ((uint32_t)(reg(h, p, kUbrrH) & 0x0F) << 8) | reg(h, p, kUbrrL);
  uint32_t per_bit = (ubrr + 1u) * 8u;
  if (!((reg(h, p, kUcsrA) >> kBitU2x) & 1)) per_bit *= 2u;
  return per_bit;
}

static uint32_t frame_bits(const htsa* h, const port_state* p) {
  static const uint8_t kDataBits[8] = {5, 6, 7, 8, 8, 8, 8, 9};
  uint8_t c = reg(h, p, kUcsrC);
  uint8_t size = (uint8_t)(((c >> 1) & 3u) | (((reg(h, p, kUcsrB) >> kBitUcsz2) & 1u) << 2));
  uint32_t bits = 1u + kDataBits[size] + 1u + ((c >> kBitUsbs) & 1u);
  if ((c >> kBitUpm1) & 1u) bits += 1u; /* parity only when enabled (simavr always counts it) */
  return bits;
}

static uint32_t byte_cycles(const htsa* h, const port_state* p) { return bit_cycles(h, p) * frame_bits(h, p); }

/* Keeps simavr's own UART pacing at the real frame length. */
static void sync_uart_timing(port_state* p) {
  uint32_t cpb = byte_cycles(p->h, p);
  if (p->uart && p->uart->cycles_per_byte != cpb) p->uart->cycles_per_byte = cpb;
}

uint32_t htsa_baud(const htsa* h, uint8_t port) {
  if (port >= HTSA_PORT_COUNT) return 0;
  const port_state* p = &h->ports[port];
  if (!port_rx_on(h, p) && !port_tx_on(h, p)) return 0;
  return h->avr->frequency / bit_cycles(h, p);
}

uint32_t htsa_byte_cycles(const htsa* h, uint8_t port) {
  if (port >= HTSA_PORT_COUNT) return 0;
  const port_state* p = &h->ports[port];
  if (!port_rx_on(h, p) && !port_tx_on(h, p)) return 0;
  return byte_cycles(h, p);
}

/* ---- IRQ hooks ---- */

static void on_tx_byte(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  port_state* p = (port_state*)param;
  htsa* h = p->h;
  sync_uart_timing(p);
  uint64_t now = htsa_now(h);
  uint64_t bt = byte_cycles(h, p);
  uint64_t start = now;
  /* Written within half a byte time of the previous byte's end: the chip would have had it in
   * its TX buffer already (simavr raises UDRE only at the end of a slot), so it follows on. */
  if (p->tx_line_free > 0 && now < p->tx_line_free + bt / 2u) start = p->tx_line_free;
  if (start < now && start + bt < now) start = now;
  uint64_t end = start + bt;
  queue_push(&p->tx, end, (uint8_t)value);
  p->tx_line_free = end;
  p->tx_burst_open = 1;
  p->tx_recheck = 0;
  p->stats[HTSA_STAT_TX_BYTES]++;
  h->stop_inner = 1; /* the burst's end is a new event for the run loop */
}

static void on_xon(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  port_state* p = (port_state*)param;
  if (value && p->xoff) {
    p->xoff = 0;
    p->h->stop_inner = 1;
  }
}

static void on_xoff(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  port_state* p = (port_state*)param;
  if (!value && p->xoff) p->h->stop_inner = 1; /* simavr clears XOFF just before it raises XON */
  p->xoff = value ? 1 : 0;
}

static void on_ubrr_write(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  sync_uart_timing((port_state*)param);
}

/* A few live instances at most: a linear table maps simavr's core back to its harness. */
#define HTSA_MAX_INSTANCES 64
static htsa* g_instances[HTSA_MAX_INSTANCES];

static htsa* lookup(const avr_t* avr) {
  for (int i = 0; i < HTSA_MAX_INSTANCES; i++)
    if (g_instances[i] && g_instances[i]->avr == avr) return g_instances[i];
  return NULL;
}

/* Called from inside avr_reset(): by htsa_reset, or by simavr's watchdog. */
static void on_core_reset(avr_t* avr) {
  htsa* h = lookup(avr);
  if (!h) return;
  h->cycle_at_reset = avr->cycle;
  h->reset_seen = 1;
  if (h->core_reset) h->core_reset(avr);
}

static uint16_t read_sp(const htsa* h) {
  return (uint16_t)(h->avr->data[kAddrSpl] | (h->avr->data[kAddrSph] << 8));
}

/* After simavr reset the core (it zeroes avr->cycle): keep time monotonic, restart the
 * per-boot measurements, note the cause. */
static void finish_reset(htsa* h) {
  if (!h->reset_seen) return;
  h->reset_seen = 0;
  if (h->avr->cycle < h->cycle_at_reset) h->cycle_base += h->cycle_at_reset;
  h->reset_count++;
  if (h->explicit_reset) {
    h->reset_cause = h->next_reset_cause;
  } else {
    h->reset_cause = HTSA_RESET_WATCHDOG;
    h->watchdog_resets++;
  }
  h->explicit_reset = 0;
  h->sp_min = read_sp(h);
  h->sp_split = 0;
  for (int i = 0; i < HTSA_PROFILE_SLOTS; i++) h->profiles[i].in_call = 0;
  for (int i = 0; i < HTSA_PORT_COUNT; i++) h->ports[i].xoff = 0;
}

/* ---- open / close ---- */

static void set_error(char* err, size_t len, const char* msg, const char* detail) {
  if (err && len) snprintf(err, len, "%s%s%s", msg, detail ? ": " : "", detail ? detail : "");
}

static avr_io_t* find_io(avr_t* avr, const char* kind, int nth) {
  for (avr_io_t* io = avr->io_port; io; io = io->next) {
    if (io->kind && strcmp(io->kind, kind) == 0) {
      if (nth == 0) return io;
      nth--;
    }
  }
  return NULL;
}

static avr_uart_t* find_uart(avr_t* avr, char name) {
  for (int n = 0;; n++) {
    avr_io_t* io = find_io(avr, "uart", n);
    if (!io) return NULL;
    avr_uart_t* u = (avr_uart_t*)io;
    if (u->name == name) return u;
  }
}

static void free_firmware(elf_firmware_t* f) {
  free(f->flash);
  free(f->eeprom);
#if ELF_SYMBOLS
  if (f->symbol) {
    for (uint32_t i = 0; i < f->symbolcount; i++) free(f->symbol[i]);
    free(f->symbol);
  }
#endif
  f->flash = NULL;
  f->eeprom = NULL;
}

static void no_wall_clock_sleep(avr_t* avr, avr_cycle_count_t how_long) {
  (void)avr;
  (void)how_long;
}

htsa* htsa_open(const char* elf_path, uint32_t freq_hz, char* err, size_t err_len) {
  avr_global_logger_set(quiet_logger);
  int slot = -1;
  for (int i = 0; i < HTSA_MAX_INSTANCES; i++)
    if (!g_instances[i]) { slot = i; break; }
  if (slot < 0) { set_error(err, err_len, "too many simulated boards", NULL); return NULL; }
  elf_firmware_t fw;
  memset(&fw, 0, sizeof fw);
  if (elf_path) {
    FILE* probe = fopen(elf_path, "rb");
    if (!probe) { set_error(err, err_len, "cannot open ELF", elf_path); return NULL; }
    fclose(probe);
  }
  if (elf_path && (elf_read_firmware(elf_path, &fw) != 0 || !fw.flash || fw.flashsize == 0)) {
    set_error(err, err_len, "not a loadable AVR ELF", elf_path);
    free_firmware(&fw);
    return NULL;
  }
  if (fw.mmcu[0] && strcmp(fw.mmcu, "atmega2560") != 0) {
    set_error(err, err_len, "ELF is tagged for another MCU", fw.mmcu);
    free_firmware(&fw);
    return NULL;
  }
  avr_t* avr = avr_make_mcu_by_name("atmega2560");
  if (!avr) { set_error(err, err_len, "libsimavr has no atmega2560", NULL); free_firmware(&fw); return NULL; }
  htsa* h = calloc(1, sizeof *h);
  if (!h) { free(avr); free_firmware(&fw); set_error(err, err_len, "out of memory", NULL); return NULL; }
  h->avr = avr;
  g_instances[slot] = h;
  avr_init(avr);
  avr->log = LOG_ERROR;
  fw.frequency = freq_hz ? freq_hz : HTSA_DEFAULT_HZ;
  strcpy(fw.mmcu, "atmega2560");
  memset(avr->flash, 0xFF, (size_t)avr->flashend + 1u); /* erased, as a chip fresh from the factory */
  if (elf_path) avr_load_firmware(avr, &fw);
  avr->frequency = fw.frequency;
  free_firmware(&fw);
  avr->sleep = no_wall_clock_sleep;
  h->core_reset = avr->reset;
  avr->reset = on_core_reset;
  h->wdt = (avr_watchdog_t*)find_io(avr, "watchdog", 0);
  h->eeprom = (avr_eeprom_t*)find_io(avr, "eeprom", 0);

  for (int i = 0; i < HTSA_PORT_COUNT; i++) {
    port_state* p = &h->ports[i];
    p->h = h;
    p->index = i;
    p->base = kUartBase[i];
    p->uart = find_uart(avr, (char)('0' + i));
    uint32_t flags = 0; /* no stdio console, no usleep on polling */
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0' + i), &flags);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0' + i), UART_IRQ_OUTPUT), on_tx_byte, p);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0' + i), UART_IRQ_OUT_XON), on_xon, p);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0' + i), UART_IRQ_OUT_XOFF), on_xoff, p);
    avr_irq_register_notify(avr_iomem_getirq(avr, (avr_io_addr_t)(p->base + kUbrrL), NULL, AVR_IOMEM_IRQ_ALL),
                            on_ubrr_write, p);
  }
  if (!h->ports[0].uart || !h->ports[1].uart || !h->ports[2].uart || !h->eeprom) {
    set_error(err, err_len, "libsimavr's atmega2560 lacks a UART or the EEPROM", NULL);
    htsa_close(h);
    return NULL;
  }
  h->reset_cause = HTSA_RESET_POWER_ON;
  h->sp_min = read_sp(h);
  return h;
}

void htsa_close(htsa* h) {
  if (!h) return;
  for (int i = 0; i < HTSA_MAX_INSTANCES; i++)
    if (g_instances[i] == h) g_instances[i] = NULL;
  for (int i = 0; i < HTSA_PORT_COUNT; i++) {
    free(h->ports[i].tx.items);
    free(h->ports[i].rx.items);
  }
  for (int i = 0; i < HTSA_PROFILE_SLOTS; i++) {
    free(h->profiles[i].starts);
    free(h->profiles[i].durations);
  }
  if (h->avr) {
    h->avr->reset = h->core_reset;
    avr_terminate(h->avr);
    free(h->avr);
  }
  free(h);
}

/* ---- RX delivery ---- */

static void deliver_rx(htsa* h, uint64_t now) {
  for (int i = 0; i < HTSA_PORT_COUNT; i++) {
    port_state* p = &h->ports[i];
    while (!queue_empty(&p->rx) && queue_front(&p->rx)->cycle <= now) {
      timed_byte* b = queue_front(&p->rx);
      if (!port_rx_on(h, p)) { /* receiver off: the byte is lost, as on the chip */
        p->stats[HTSA_STAT_RX_DROPPED_OFF]++;
        queue_pop(&p->rx);
        continue;
      }
      avr_uart_t* u = p->uart;
      if (p->xoff || uart_fifo_isfull(&u->input)) {
        if (!b->held) { b->held = 1; p->stats[HTSA_STAT_RX_XOFF_HELD]++; }
        break; /* wait for XON: later bytes keep their order behind this one */
      }
      sync_uart_timing(p);
      unsigned unread = uart_fifo_get_read_size(&u->input);
      if (unread >= kHwRxFifoBytes) p->stats[HTSA_STAT_RX_HW_OVERRUN]++;
      avr_raise_irq(u->io.irq + UART_IRQ_INPUT, b->value);
      if (unread == 0 && uart_fifo_get_read_size(&u->input) == 1) {
        /* The stop bit is in now: the byte is readable at once, not a byte time later. */
        u->rxc_raise_time = h->avr->cycle;
        u->rx_cnt = 0;
        avr_raise_interrupt(h->avr, &u->rxc);
      }
      p->stats[HTSA_STAT_RX_BYTES]++;
      queue_pop(&p->rx);
    }
  }
}

static uint64_t next_rx_event(htsa* h) {
  uint64_t next = UINT64_MAX;
  for (int i = 0; i < HTSA_PORT_COUNT; i++) {
    port_state* p = &h->ports[i];
    if (queue_empty(&p->rx) || p->xoff) continue;
    if (queue_front(&p->rx)->cycle < next) next = queue_front(&p->rx)->cycle;
  }
  return next;
}

int htsa_write_rx(htsa* h, uint8_t port, const uint8_t* data, size_t n, uint64_t start) {
  if (port >= HTSA_PORT_COUNT) return -1;
  port_state* p = &h->ports[port];
  if (!port_rx_on(h, p)) {
    p->stats[HTSA_STAT_RX_DROPPED_OFF] += n;
    return -2;
  }
  uint64_t bt = byte_cycles(h, p);
  uint64_t now = htsa_now(h);
  uint64_t t = start > p->rx_line_free ? start : p->rx_line_free;
  if (t < now) t = now; /* a byte cannot start in the past */
  for (size_t i = 0; i < n; i++) {
    t += bt;
    if (queue_push(&p->rx, t, data[i]) != 0) return -3;
  }
  p->rx_line_free = t;
  return 0;
}

/* ---- TX ---- */

int64_t htsa_read_tx(htsa* h, uint8_t port, uint8_t* data, uint64_t* done, size_t max) {
  if (port >= HTSA_PORT_COUNT) return -1;
  port_state* p = &h->ports[port];
  uint64_t now = htsa_now(h);
  size_t n = 0;
  while (n < max && !queue_empty(&p->tx) && queue_front(&p->tx)->cycle <= now) {
    data[n] = queue_front(&p->tx)->value;
    if (done) done[n] = queue_front(&p->tx)->cycle;
    n++;
    queue_pop(&p->tx);
  }
  return (int64_t)n;
}

/* The burst on p has ended at the cycle its last stop bit left, if the driver has nothing more
 * to send: its data-register-empty interrupt is off (an interrupt-driven driver turns it off when
 * its ring is empty). A driver that polls UDRE can look idle between two bytes: that only costs
 * the peer an extra look at an incomplete packet. While UDRIE stays on the harness looks again
 * every eighth of a byte time, and gives up waiting after four byte times. */
static int tx_went_idle(htsa* h, port_state* p, uint64_t now) {
  if (!p->tx_burst_open || now < p->tx_line_free) return 0;
  if (p->tx_recheck && now < p->tx_recheck) return 0;
  uint64_t bt = byte_cycles(h, p);
  int udrie = (reg(h, p, kUcsrB) >> kBitUdrie) & 1;
  if (udrie && now < p->tx_line_free + 4u * bt) {
    p->tx_recheck = now + bt / 8u + 1u;
    return 0;
  }
  p->tx_burst_open = 0;
  p->tx_recheck = 0;
  return 1;
}

static uint64_t next_tx_event(htsa* h) {
  uint64_t next = UINT64_MAX;
  for (int i = 0; i < HTSA_PORT_COUNT; i++) {
    port_state* p = &h->ports[i];
    if (!p->tx_burst_open) continue;
    uint64_t t = p->tx_recheck ? p->tx_recheck : p->tx_line_free;
    if (t < next) next = t;
  }
  return next;
}

/* ---- the run loop ---- */

static avr_cycle_count_t wake_timer(avr_t* avr, avr_cycle_count_t when, void* param) {
  (void)avr;
  (void)when;
  (void)param;
  return 0; /* only there so that a sleeping core stops at the harness's next event */
}

static void profile_record(profile_slot* s, uint64_t start, uint64_t cycles) {
  s->calls++;
  if (s->count == s->capacity) { /* grow: a long run keeps every call, the bench needs them all */
    size_t cap = s->capacity ? 2 * s->capacity : HTSA_PROFILE_INITIAL;
    uint64_t* st = realloc(s->starts, cap * sizeof *st);
    if (st) s->starts = st;
    uint64_t* du = st ? realloc(s->durations, cap * sizeof *du) : NULL;
    if (du) s->durations = du;
    if (!st || !du) {
      s->oom = 1;
      return;
    }
    s->capacity = cap;
  }
  s->starts[s->count] = start;
  s->durations[s->count] = cycles;
  s->count++;
}

static void profile_step(htsa* h, uint16_t sp) {
  avr_t* avr = h->avr;
  for (int i = 0; i < h->profiles_active; i++) {
    profile_slot* s = &h->profiles[i];
    /* Returned: the return address is off the stack and the core is at it. SP alone is not enough:
       SP is written a byte at a time (SPH, then SPL), so a callee freeing a frame across a 256-byte
       page passes through an SP above the entry's for one instruction. */
    if (s->in_call && sp > s->entry_sp && avr->pc == s->return_pc) {
      uint64_t now = htsa_now(h);
      profile_record(s, s->start, now - s->start);
      s->in_call = 0;
    }
    if (!s->in_call && avr->pc == s->pc) {
      s->in_call = 1;
      s->entry_sp = sp;
      /* The 3-byte return address, pushed low byte first: high byte at SP+1 (word address). */
      s->return_pc = 2u * (((uint32_t)avr->data[sp + 1] << 16) | ((uint32_t)avr->data[sp + 2] << 8) |
                           (uint32_t)avr->data[sp + 3]);
      s->start = htsa_now(h);
    }
  }
}

static int core_error(htsa* h, int state) {
  const char* what = state == cpu_Crashed ? "the core crashed" : state == cpu_Done ? "the core stopped (sleep with interrupts off)" : "the core is stopped";
  snprintf(h->error, sizeof h->error, "%s at pc 0x%05x, cycle %llu%s%.200s", what, (unsigned)h->avr->pc,
           (unsigned long long)htsa_now(h), g_last_log[0] ? ": " : "", g_last_log);
  return state == cpu_Crashed ? HTSA_ERR_CRASHED : state == cpu_Done ? HTSA_ERR_DONE : HTSA_ERR_STOPPED;
}

static int state_ok(int state) { return state == cpu_Running || state == cpu_Sleeping; }

/* Code moves SP with two byte writes, SPH first (gcc's prologues and the C start-up): between
 * them SP is neither the old nor the new value (up to 255 bytes too low), so the stack watermark
 * skips that instant. The instruction just run is looked at rather than hooking the SP registers'
 * I/O IRQs, which costs a third of the run time. */
enum { kOutMask = 0xFE0F, kOutSph = 0xBE0E, kOutSpl = 0xBE0D }; /* OUT 0x3E / 0x3D, Rr */

static void track_sp_writes(htsa* h, avr_flashaddr_t pc) {
  if (pc + 1u > h->avr->flashend) return;
  uint16_t op = (uint16_t)(h->avr->flash[pc] | (h->avr->flash[pc + 1u] << 8));
  if ((op & kOutMask) == kOutSph) h->sp_split = 1;
  else if ((op & kOutMask) == kOutSpl) h->sp_split = 0;
}

static int run_until(htsa* h, uint64_t target) {
  avr_t* avr = h->avr;
  int wake_armed = 0;
  h->stop_inner = 0;
  while (h->cycle_base + avr->cycle < target && !h->stop_inner) {
    if (avr->state == cpu_Sleeping && !wake_armed) {
      /* A sleeping core jumps to its next cycle timer: make the harness's next event one. */
      avr_cycle_timer_cancel(avr, wake_timer, h);
      avr_cycle_timer_register(avr, target - htsa_now(h), wake_timer, h);
      wake_armed = 1;
    }
    avr_flashaddr_t pc = avr->pc;
    int state = avr_run(avr);
    if (h->reset_seen) {
      finish_reset(h);
      wake_armed = 0;
    }
    if (!state_ok(state)) return core_error(h, state);
    track_sp_writes(h, pc);
    uint16_t sp = read_sp(h);
    if (sp < h->sp_min && !h->sp_split) h->sp_min = sp;
    if (h->profiles_active) profile_step(h, sp);
  }
  if (wake_armed) avr_cycle_timer_cancel(avr, wake_timer, h);
  return 0;
}

int htsa_advance(htsa* h, uint64_t until, uint64_t* reached) {
  int rc = HTSA_REACHED;
  if (!state_ok(h->avr->state)) {
    rc = core_error(h, h->avr->state);
  } else {
    for (;;) {
      uint64_t now = htsa_now(h);
      deliver_rx(h, now);
      int idle = 0;
      for (int i = 0; i < HTSA_PORT_COUNT; i++) idle |= tx_went_idle(h, &h->ports[i], now);
      if (idle) { rc = HTSA_TX_IDLE; break; }
      if (now >= until) break;
      uint64_t next = until;
      uint64_t rx = next_rx_event(h);
      uint64_t tx = next_tx_event(h);
      if (rx < next) next = rx;
      if (tx < next) next = tx;
      if (next <= now) next = now + 1;
      int err = run_until(h, next);
      if (err) { rc = err; break; }
    }
  }
  if (reached) *reached = htsa_now(h);
  return rc;
}

/* ---- reset, EEPROM, inspection ---- */

int htsa_reset(htsa* h, uint8_t cause) {
  avr_t* avr = h->avr;
  if (cause > HTSA_RESET_WATCHDOG) return -1;
  if (cause == HTSA_RESET_POWER_ON || cause == HTSA_RESET_BROWN_OUT)
    memset(avr->data + kFirstSram, 0, (size_t)avr->ramend + 1u - kFirstSram); /* SRAM lost its power */
  if (cause == HTSA_RESET_WATCHDOG && h->wdt) { /* let simavr's watchdog do its own reset */
    h->wdt->reset_context.avr_run = avr->run;
    h->wdt->reset_context.wdrf = 1;
  }
  h->explicit_reset = 1;
  h->next_reset_cause = cause;
  avr_reset(avr);
  finish_reset(h);
  switch (cause) {
    case HTSA_RESET_POWER_ON: avr_regbit_set(avr, avr->reset_flags.porf); break;
    case HTSA_RESET_EXTERNAL: avr_regbit_set(avr, avr->reset_flags.extrf); break;
    case HTSA_RESET_BROWN_OUT: avr_regbit_set(avr, avr->reset_flags.borf); break;
    default: break; /* WDRF was set by the watchdog module */
  }
  return 0;
}

uint8_t htsa_reset_cause(const htsa* h) { return h->reset_cause; }
uint32_t htsa_reset_count(const htsa* h) { return h->reset_count; }
uint32_t htsa_watchdog_resets(const htsa* h) { return h->watchdog_resets; }

uint32_t htsa_eeprom_size(const htsa* h) { return h->eeprom->size; }

/* simavr 1.6's EEPROM ioctl does the copy but returns -1 either way, so its result is not used:
 * the arguments are checked here instead. */
size_t htsa_eeprom_get(const htsa* h, uint8_t* out, size_t max) {
  size_t n = max < h->eeprom->size ? max : h->eeprom->size;
  if (n == 0 || !out) return 0;
  avr_eeprom_desc_t desc = {.ee = out, .offset = 0, .size = (uint32_t)n};
  avr_ioctl(h->avr, AVR_IOCTL_EEPROM_GET, &desc);
  return n;
}

int htsa_eeprom_set(htsa* h, const uint8_t* data, size_t n) {
  if (n == 0 || !data || n > h->eeprom->size) return -1;
  avr_eeprom_desc_t desc = {.ee = (uint8_t*)data, .offset = 0, .size = (uint32_t)n};
  avr_ioctl(h->avr, AVR_IOCTL_EEPROM_SET, &desc);
  return 0;
}

uint64_t htsa_stat(const htsa* h, uint8_t port, uint8_t which) {
  if (port >= HTSA_PORT_COUNT || which > HTSA_STAT_RX_BYTES) return 0;
  return h->ports[port].stats[which];
}

int htsa_data_read(const htsa* h, uint32_t addr, uint8_t* out, size_t n) {
  if ((uint64_t)addr + n > (uint64_t)h->avr->ramend + 1u) return -1;
  memcpy(out, h->avr->data + addr, n);
  return 0;
}

uint32_t htsa_ramend(const htsa* h) { return h->avr->ramend; }
uint32_t htsa_pc(const htsa* h) { return h->avr->pc; }
uint16_t htsa_sp(const htsa* h) { return read_sp(h); }
uint16_t htsa_sp_min(const htsa* h) { return h->sp_min; }
void htsa_sp_min_clear(htsa* h) { h->sp_min = read_sp(h); }
int htsa_state(const htsa* h) { return h->avr->state; }
const char* htsa_error(const htsa* h) { return h->error; }

int htsa_hang_main_loop(htsa* h, uint32_t loop_pc) {
  avr_t* avr = h->avr;
  if (loop_pc > avr->flashend) return -1;
  /* Wait for a point in the main line (interrupts on, no ISR running), as a hang there would be:
   * the ISRs go on, only the main loop stops. */
  for (int i = 0; i < 100000; i++) {
    if (avr->sreg[S_I] && avr->interrupts.running_ptr == 0) {
      avr->pc = loop_pc;
      return 0;
    }
    int state = avr_run(avr);
    if (h->reset_seen) finish_reset(h);
    if (!state_ok(state)) return core_error(h, state);
  }
  return -1;
}

int htsa_profile_add(htsa* h, uint32_t pc) {
  for (int i = 0; i < HTSA_PROFILE_SLOTS; i++) {
    profile_slot* s = &h->profiles[i];
    if (s->used) continue;
    memset(s, 0, sizeof *s);
    s->used = 1;
    s->pc = pc;
    h->profiles_active = i + 1;
    return i;
  }
  return -1;
}

int64_t htsa_profile_take(htsa* h, int slot, uint64_t* start, uint64_t* cycles, size_t max) {
  if (slot < 0 || slot >= HTSA_PROFILE_SLOTS || !h->profiles[slot].used) return -1;
  profile_slot* s = &h->profiles[slot];
  if (s->oom) return -2;
  size_t left = s->count - s->head;
  size_t n = left < max ? left : max;
  if (n) {
    memcpy(start, s->starts + s->head, n * sizeof *start);
    memcpy(cycles, s->durations + s->head, n * sizeof *cycles);
    s->head += n;
  }
  if (s->head == s->count) s->head = s->count = 0; /* all taken: refill from the start */
  return (int64_t)n;
}

uint64_t htsa_profile_calls(const htsa* h, int slot) {
  if (slot < 0 || slot >= HTSA_PROFILE_SLOTS) return 0;
  return h->profiles[slot].calls;
}

int htsa_load_bootloader(htsa* h, uint32_t addr, const uint8_t* image, size_t n) {
  avr_t* avr = h->avr;
  if (addr < kBootSectionStart || n == 0 || (uint64_t)addr + n > (uint64_t)avr->flashend + 1u) return -1;
  memcpy(avr->flash + addr, image, n);
  avr->codeend = avr->flashend; /* the application may now be written anywhere below it */
  avr->reset_pc = addr;         /* BOOTRST programmed: every reset starts the bootloader */
  h->bootloader_pc = addr;
  return htsa_reset(h, HTSA_RESET_POWER_ON);
}

uint32_t htsa_bootloader_pc(const htsa* h) { return h->bootloader_pc; }

int htsa_flash_read(const htsa* h, uint32_t addr, uint8_t* out, size_t n) {
  if ((uint64_t)addr + n > (uint64_t)h->avr->flashend + 1u) return -1;
  memcpy(out, h->avr->flash + addr, n);
  return 0;
}
