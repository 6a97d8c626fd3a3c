/* A tiny ATmega2560 program that exercises the simavr harness before the real firmware exists.
 *
 * UART0 at 115200 (U2X, UBRR 16), UART1 and UART2 at 38400 (U2X, UBRR 51), all polled 8N1.
 * On boot it sends 0xA0 and the MCUSR value it found (the reset cause) on UART0. Every byte
 * received on a port is echoed on the same port, except these commands on UART0:
 *   0xC1 n        stop reading every UART for n milliseconds (fills the receive FIFOs)
 *   0xC2 lo hi v  write EEPROM[hi:lo] = v, answer 0xC2
 *   0xC3 lo hi    answer 0xC3 and EEPROM[hi:lo]
 *   0xC4          enable the watchdog (60 ms) and hang without feeding it
 *   0xC5          sleep with interrupts off (the core can never wake up)
 *   0xC6          answer 0xC6 and the lowest stack pointer byte pair seen (lo, hi) after a
 *                 deliberately deep call chain (to test the stack measurement)
 */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <stdint.h>
#include <util/delay.h>

uint8_t mcusr_at_boot __attribute__((section(".noinit")));

/* Runs before main: after a watchdog reset the watchdog stays on at 16 ms, so it must be
 * switched off first thing, and MCUSR read before it is cleared. */
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void) {
  mcusr_at_boot = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

typedef struct {
  volatile uint8_t* ucsra;
  volatile uint8_t* ucsrb;
  volatile uint8_t* ucsrc;
  volatile uint16_t* ubrr;
  volatile uint8_t* udr;
} uart_regs;

static const uart_regs kUarts[3] = {
    {&UCSR0A, &UCSR0B, &UCSR0C, &UBRR0, &UDR0},
    {&UCSR1A, &UCSR1B, &UCSR1C, &UBRR1, &UDR1},
    {&UCSR2A, &UCSR2B, &UCSR2C, &UBRR2, &UDR2},
};

static void uart_begin(const uart_regs* u, uint16_t ubrr) {
  *u->ucsra = (uint8_t)(1u << U2X0);
  *u->ubrr = ubrr;
  *u->ucsrc = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00)); /* 8N1 */
  *u->ucsrb = (uint8_t)((1u << RXEN0) | (1u << TXEN0));
}

static int uart_ready(const uart_regs* u) { return (*u->ucsra >> RXC0) & 1u; }
static uint8_t uart_get(const uart_regs* u) { return *u->udr; }
static void uart_put(const uart_regs* u, uint8_t v) {
  while (!((*u->ucsra >> UDRE0) & 1u)) {
  }
  *u->udr = v;
}

static uint8_t wait_byte(const uart_regs* u) {
  while (!uart_ready(u)) {
  }
  return uart_get(u);
}

static volatile uint16_t g_sp_low = 0xFFFF;

static void __attribute__((noinline)) deep(uint8_t n) {
  volatile uint8_t pad[32];
  pad[0] = n;
  uint16_t sp = SP;
  if (sp < g_sp_low) g_sp_low = sp;
  if (n) deep((uint8_t)(n - 1));
  pad[1] = pad[0];
}

static void command(uint8_t c) {
  const uart_regs* host = &kUarts[0];
  switch (c) {
    case 0xC1: {
      uint8_t ms = wait_byte(host);
      while (ms--) _delay_ms(1);
      break;
    }
    case 0xC2: {
      uint16_t addr = wait_byte(host);
      addr |= (uint16_t)wait_byte(host) << 8;
      eeprom_update_byte((uint8_t*)addr, wait_byte(host));
      uart_put(host, 0xC2);
      break;
    }
    case 0xC3: {
      uint16_t addr = wait_byte(host);
      addr |= (uint16_t)wait_byte(host) << 8;
      uart_put(host, 0xC3);
      uart_put(host, eeprom_read_byte((const uint8_t*)addr));
      break;
    }
    case 0xC4:
      wdt_enable(WDTO_60MS);
      for (;;) {
      }
    case 0xC5:
      cli();
      set_sleep_mode(SLEEP_MODE_PWR_DOWN);
      sleep_enable();
      sleep_cpu();
      break;
    case 0xC6:
      deep(10);
      uart_put(host, 0xC6);
      uart_put(host, (uint8_t)(g_sp_low & 0xFF));
      uart_put(host, (uint8_t)(g_sp_low >> 8));
      break;
    default:
      uart_put(host, c);
      break;
  }
}

int main(void) {
  uart_begin(&kUarts[0], 16);
  uart_begin(&kUarts[1], 51);
  uart_begin(&kUarts[2], 51);
  uart_put(&kUarts[0], 0xA0);
  uart_put(&kUarts[0], mcusr_at_boot);
  for (;;) {
    if (uart_ready(&kUarts[0])) command(uart_get(&kUarts[0]));
    for (uint8_t i = 1; i < 3; i++)
      if (uart_ready(&kUarts[i])) uart_put(&kUarts[i], uart_get(&kUarts[i]));
  }
}
