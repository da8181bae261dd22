/*
 * harness.c - hardware-in-the-loop harness: the real firmware ELF on a simulated
 * ATmega328P (Debian's libsimavr), in real time.
 *
 *   harness FIRMWARE.elf [--start-delay-ms N] [--no-mpu] [--report-rx]
 *
 * - UART0 is bridged to a fresh pseudo-terminal whose name is printed first
 *   ("PTY /dev/pts/N"), so tests can run in parallel.  The CPU is held in reset until a
 *   client opens that pty (plus --start-delay-ms, default 30), because pyserial flushes
 *   its input when it opens the port and would otherwise eat the banner.
 * - An MPU-6050 is emulated on the TWI bus at 0x68, serving the raw values the test
 *   chooses (with a +0/+1 LSB alternation so that the firmware does not see a stuck
 *   sensor), or not answering at all when removed.
 * - The servo pulses on pins 9 (PB1) and 10 (PB2) are measured edge to edge.
 * - The simulation is paced to the wall clock (CLOCK_MONOTONIC), so the firmware's
 *   millis() and the host's time.monotonic() run together.
 *
 * Reports (stdout, one per line; simavr's own chatter is sent to stderr):
 *   PTY <path>
 *   READY <mono_us>                             the CPU started
 *   SERVO <pin> <width_us> <sim_us> <mono_us>   a pulse width changed; times of its falling edge
 *   RX <n> <sim_us> <mono_us>                   (--report-rx) n host bytes read from the pty, at
 *                                               simulated time sim_us; they go to the UART's input
 *                                               at once and reach the CPU at the baud rate
 *   RESET <cause> <sim_us> <mono_us>            cause = watchdog | external
 *   OK <command>                                a command from stdin was applied
 *   SRAM static <bytes> stack <bytes> free <bytes>   on quit: static data, deepest stack, gap
 *   ERR <message>
 * Commands (stdin, one per line):
 *   imu AX AY AZ GX GY GZ    raw LSB the sensor serves from now on
 *   dither 0|1               alternate +0/+1 LSB between samples (default 1)
 *   mpu 0|1                  sensor removed / present
 *   reset                    external reset (reset button, or DTR on an Uno)
 *   hang                     jump into the firmware's _exit loop (interrupts off) to fake a hung loop
 *   quit
 * The process never calls simavr's uart_pty (whose stop can hang); it exits directly.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_twi.h"
#include "avr_uart.h"
#include "sim_avr.h"
#include "sim_elf.h"

#define F_CPU_HZ 16000000u
#define SLICE_CYCLES 8000u /* 0.5 ms of simulated time between I/O services */
#define MCUSR_ADDR 0x54    /* data-space address of MCUSR on the ATmega328P */
#define BIT_PORF 0x01
#define BIT_EXTRF 0x02
#define MPU_ADDR 0x68
#define MPU_REG_DATA 0x3B
#define MPU_REG_WHO_AM_I 0x75

static avr_t *avr;
static FILE *report;           /* the real stdout */
static int pty_master = -1;
static uint64_t wall_base_us;  /* monotonic time matching cycle_base */
static uint64_t cycle_base;

/* ---- clocks and reports ------------------------------------------------------ */

static uint64_t mono_us(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u;
}

static uint64_t sim_us(void)
{
    return (avr->cycle - cycle_base) / (F_CPU_HZ / 1000000u);
}

static void say(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vfprintf(report, fmt, ap);
    va_end(ap);
    fputc('\n', report);
    fflush(report);
}

/* ---- UART0 <-> pty ------------------------------------------------------------- */

static uint8_t rx_buf[4096]; /* host -> AVR bytes not yet taken by the UART */
static size_t rx_head, rx_tail;
static uint8_t tx_buf[4096]; /* AVR -> host bytes not yet written to the pty */
static size_t tx_len;
static int uart_room = 1;
static avr_irq_t *uart_in;
static int report_rx; /* --report-rx: timing of host bytes, for the fail-safe measurement */

static void on_uart_out(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (tx_len < sizeof(tx_buf))
        tx_buf[tx_len++] = (uint8_t)value;
}

static void on_uart_xon(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)value;
    (void)param;
    uart_room = 1;
}

static void on_uart_xoff(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    if (value)
        uart_room = 0;
}

static void service_uart(void)
{
    if (rx_head == rx_tail) {
        rx_head = rx_tail = 0;
        ssize_t n = read(pty_master, rx_buf, sizeof(rx_buf));
        if (n > 0) {
            rx_tail = (size_t)n;
            if (report_rx)
                say("RX %zd %llu %llu", n, (unsigned long long)sim_us(), (unsigned long long)mono_us());
        }
    }
    while (uart_room && rx_head < rx_tail)
        avr_raise_irq(uart_in, rx_buf[rx_head++]);
    if (tx_len) {
        ssize_t n = write(pty_master, tx_buf, tx_len);
        if (n > 0) {
            memmove(tx_buf, tx_buf + n, tx_len - (size_t)n);
            tx_len -= (size_t)n;
        } else if (n < 0 && errno != EAGAIN && errno != EINTR) {
            tx_len = 0; /* nobody listening: the bytes are lost, as on a real wire */
        }
    }
}

static void open_pty(void)
{
    pty_master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
    if (pty_master < 0 || grantpt(pty_master) || unlockpt(pty_master)) {
        say("ERR cannot create a pty: %s", strerror(errno));
        exit(1);
    }
    const char *name = ptsname(pty_master);
    /* Raw mode from the start: no echo of host bytes back to the host, no line editing. */
    int slave = open(name, O_RDWR | O_NOCTTY);
    if (slave >= 0) {
        struct termios t;
        if (tcgetattr(slave, &t) == 0) {
            cfmakeraw(&t);
            tcsetattr(slave, TCSANOW, &t);
        }
        close(slave);
    }
    say("PTY %s", name);
}

static int client_connected(void)
{
    struct pollfd p = {.fd = pty_master, .events = POLLOUT};
    return poll(&p, 1, 0) >= 0 && !(p.revents & POLLHUP);
}

/* ---- MPU-6050 on TWI ------------------------------------------------------------- */

static struct {
    int present;
    int dither;
    int16_t value[6]; /* ax ay az gx gy gz, raw LSB */
    uint8_t regs[128];
    uint8_t selected;  /* address byte of the current transaction, 0 = not us */
    uint8_t reg;       /* register pointer */
    int n_written;     /* data bytes written in the current transaction */
    uint32_t n_samples;
} mpu = {.present = 1, .dither = 1, .value = {0, 0, 8192, 0, 0, 0}};
static avr_irq_t *twi_in;

static void mpu_snapshot(void)
{
    int16_t d = (int16_t)(mpu.dither ? (mpu.n_samples & 1) : 0);
    mpu.n_samples++;
    int16_t temp = 0;
    int16_t out[7] = {mpu.value[0], mpu.value[1], mpu.value[2], temp, mpu.value[3], mpu.value[4],
                      mpu.value[5]};
    for (int i = 0; i < 7; i++) {
        int16_t v = (int16_t)(out[i] + (i == 3 ? 0 : d));
        mpu.regs[MPU_REG_DATA + 2 * i] = (uint8_t)((uint16_t)v >> 8);
        mpu.regs[MPU_REG_DATA + 2 * i + 1] = (uint8_t)(v & 0xFF);
    }
}

static void on_twi(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    (void)param;
    avr_twi_msg_irq_t v;
    v.u.v = value;
    if (v.u.twi.msg & TWI_COND_STOP)
        mpu.selected = 0;
    if (v.u.twi.msg & TWI_COND_START) {
        mpu.selected = 0;
        mpu.n_written = 0;
        if (mpu.present && (v.u.twi.addr >> 1) == MPU_ADDR) {
            mpu.selected = v.u.twi.addr;
            if (mpu.selected & 1)
                mpu_snapshot();
            avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, mpu.selected, 1));
        }
    }
    if (!mpu.selected)
        return;
    if (v.u.twi.msg & TWI_COND_WRITE) {
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_ACK, mpu.selected, 1));
        if (mpu.n_written++ == 0)
            mpu.reg = v.u.twi.data & 0x7F;
        else
            mpu.regs[mpu.reg++ & 0x7F] = v.u.twi.data;
    }
    if (v.u.twi.msg & TWI_COND_READ) {
        uint8_t data = mpu.regs[mpu.reg++ & 0x7F];
        avr_raise_irq(twi_in, avr_twi_irq_msg(TWI_COND_READ, mpu.selected, data));
    }
}

/* ---- servo pulses ------------------------------------------------------------------ */

static struct {
    int pin;
    int level;
    uint64_t rise_cycle;
    long reported_us;
} servo[2] = {{9, 0, 0, -1}, {10, 0, 0, -1}};

/* simavr 1.6 computes the compare timing of a fast-PWM timer only when TCCR1x is written,
 * so a new OCR1A/OCR1B would never show on the pin.  The chip double-buffers OCR1x and takes
 * the new value at BOTTOM; the harness does the same: it notes the write, and at the next
 * period start (a rising edge) stops and restarts Timer1's clock, which makes simavr recompute. */
#define OCR1AL_ADDR 0x88
#define OCR1BL_ADDR 0x8A
#define TCCR1B_ADDR 0x81
static int ocr_written, ocr_apply;

static void on_ocr_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)a;
    (void)addr;
    (void)v;
    (void)param;
    ocr_written = 1;
}

static void apply_ocr(void)
{
    ocr_apply = 0;
    int io = AVR_DATA_TO_IO(TCCR1B_ADDR);
    uint8_t tccr1b = avr->data[TCCR1B_ADDR];
    if (!avr->io[io].w.c)
        return;
    /* simavr only reconfigures when the clock or mode bits change: stop, then restart. */
    avr->io[io].w.c(avr, TCCR1B_ADDR, (uint8_t)(tccr1b & ~0x07), avr->io[io].w.param);
    avr->io[io].w.c(avr, TCCR1B_ADDR, tccr1b, avr->io[io].w.param);
}

static void on_servo_pin(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq;
    int i = (int)(intptr_t)param;
    int level = value != 0;
    if (level == servo[i].level)
        return;
    servo[i].level = level;
    if (level) {
        servo[i].rise_cycle = avr->cycle;
        if (ocr_written) {
            ocr_written = 0;
            ocr_apply = 1; /* right after this instruction, outside the timer's own callback */
        }
        return;
    }
    long width = (long)((avr->cycle - servo[i].rise_cycle) / (F_CPU_HZ / 1000000u));
    if (width < 100)
        return; /* the edges while Timer1 is being set up are not a pulse a servo acts on */
    if (servo[i].reported_us < 0 || labs(width - servo[i].reported_us) >= 2) {
        servo[i].reported_us = width;
        say("SERVO %d %ld %llu %llu", servo[i].pin, width, (unsigned long long)sim_us(),
            (unsigned long long)mono_us());
    }
}

/* ---- resets and the hang ----------------------------------------------------------- */

static uint32_t exit_loop_pc; /* byte address of _exit (cli; rjmp .) */
static uint32_t heap_start;   /* first SRAM byte after .data, .bss and .noinit (_end) */
static uint16_t min_sp = 0xFFFF;

static void external_reset(void)
{
    avr_reset(avr);
    avr->data[MCUSR_ADDR] = BIT_EXTRF;
    say("RESET external %llu %llu", (unsigned long long)sim_us(), (unsigned long long)mono_us());
}

/* simavr's watchdog resets the core by itself; the firmware reads and clears MCUSR first
 * thing after any reset, so a write over a set WDRF is where a watchdog reset shows. */
static void on_mcusr_write(struct avr_t *a, avr_io_addr_t addr, uint8_t v, void *param)
{
    (void)param;
    if (a->data[addr] & 0x08)
        say("RESET watchdog %llu %llu", (unsigned long long)sim_us(), (unsigned long long)mono_us());
    avr_core_watch_write(a, addr, v);
}

/* ---- commands ----------------------------------------------------------------------- */

static char cmd_buf[512];
static size_t cmd_len;
static int quit;

static void run_command(char *line)
{
    int a[6];
    if (sscanf(line, "imu %d %d %d %d %d %d", &a[0], &a[1], &a[2], &a[3], &a[4], &a[5]) == 6) {
        for (int i = 0; i < 6; i++)
            mpu.value[i] = (int16_t)a[i];
    } else if (sscanf(line, "dither %d", &a[0]) == 1) {
        mpu.dither = a[0] != 0;
    } else if (sscanf(line, "mpu %d", &a[0]) == 1) {
        mpu.present = a[0] != 0;
        mpu.selected = 0;
    } else if (strcmp(line, "reset") == 0) {
        external_reset();
    } else if (strcmp(line, "hang") == 0) {
        if (!exit_loop_pc) {
            say("ERR no _exit symbol in the firmware");
            return;
        }
        avr->sreg[S_I] = 0;
        avr->pc = exit_loop_pc;
    } else if (strcmp(line, "quit") == 0) {
        quit = 1;
    } else {
        say("ERR unknown command: %s", line);
        return;
    }
    say("OK %s", line);
}

static void service_stdin(void)
{
    for (;;) {
        struct pollfd p = {.fd = 0, .events = POLLIN};
        if (poll(&p, 1, 0) <= 0 || !(p.revents & (POLLIN | POLLHUP)))
            return;
        char c;
        ssize_t n = read(0, &c, 1);
        if (n <= 0) { /* the test went away: so do we */
            quit = 1;
            return;
        }
        if (c == '\n') {
            cmd_buf[cmd_len] = 0;
            if (cmd_len)
                run_command(cmd_buf);
            cmd_len = 0;
        } else if (cmd_len < sizeof(cmd_buf) - 1) {
            cmd_buf[cmd_len++] = c;
        }
    }
}

/* ---- main ---------------------------------------------------------------------------- */

static void no_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    (void)how_long; /* pacing is done by the main loop */
}

static void quiet_logger(avr_t *a, const int level, const char *format, va_list ap)
{
    (void)a;
    if (level <= LOG_WARNING)
        vfprintf(stderr, format, ap);
}

static void find_exit_symbol(elf_firmware_t *fw)
{
#if ELF_SYMBOLS
    for (uint32_t i = 0; i < fw->symbolcount; i++)
        if (strcmp(fw->symbol[i]->symbol, "_exit") == 0)
            exit_loop_pc = fw->symbol[i]->addr;
        else if (strcmp(fw->symbol[i]->symbol, "_end") == 0)
            heap_start = fw->symbol[i]->addr & 0xFFFF; /* data symbols carry a 0x800000 offset */
#endif
}

int main(int argc, char **argv)
{
    const char *elf = NULL;
    int start_delay_ms = 30;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--start-delay-ms") == 0 && i + 1 < argc)
            start_delay_ms = atoi(argv[++i]);
        else if (strcmp(argv[i], "--no-mpu") == 0)
            mpu.present = 0;
        else if (strcmp(argv[i], "--report-rx") == 0)
            report_rx = 1;
        else
            elf = argv[i];
    }
    /* Reports keep the real stdout; simavr prints chatter with printf, so fd 1 -> stderr. */
    report = fdopen(dup(1), "w");
    dup2(2, 1);
    signal(SIGPIPE, SIG_IGN);
    if (!elf) {
        say("ERR usage: harness FIRMWARE.elf [--start-delay-ms N] [--no-mpu] [--report-rx]");
        return 2;
    }

    elf_firmware_t fw;
    memset(&fw, 0, sizeof(fw));
    if (elf_read_firmware(elf, &fw) != 0) {
        say("ERR cannot read %s", elf);
        return 1;
    }
    avr_global_logger_set(quiet_logger);
    avr = avr_make_mcu_by_name("atmega328p");
    if (!avr) {
        say("ERR simavr has no atmega328p");
        return 1;
    }
    avr_init(avr);
    avr_load_firmware(avr, &fw);
    avr->frequency = F_CPU_HZ;
    avr->sleep = no_sleep;
    find_exit_symbol(&fw);
    avr_register_io_write(avr, MCUSR_ADDR, on_mcusr_write, NULL);
    avr_register_io_write(avr, OCR1AL_ADDR, on_ocr_write, NULL);
    avr_register_io_write(avr, OCR1BL_ADDR, on_ocr_write, NULL);

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    flags &= ~(uint32_t)(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            on_uart_out, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            on_uart_xon, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            on_uart_xoff, NULL);

    twi_in = avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), on_twi,
                            NULL);

    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_PIN1),
                            on_servo_pin, (void *)(intptr_t)0);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('B'), IOPORT_IRQ_PIN2),
                            on_servo_pin, (void *)(intptr_t)1);

    open_pty();

    /* Hold the CPU until the host has opened (and flushed) its end. */
    while (!quit && !client_connected()) {
        service_stdin();
        usleep(2000);
    }
    usleep((useconds_t)start_delay_ms * 1000u);
    avr_reset(avr);
    avr->data[MCUSR_ADDR] = BIT_PORF;
    cycle_base = avr->cycle;
    wall_base_us = mono_us();
    say("READY %llu", (unsigned long long)wall_base_us);

    while (!quit) {
        uint64_t target = avr->cycle + SLICE_CYCLES;
        while (avr->cycle < target) {
            int state = avr_run(avr);
            if (ocr_apply)
                apply_ocr();
            uint16_t sp = (uint16_t)(avr->data[0x5D] | (avr->data[0x5E] << 8));
            if (sp < min_sp)
                min_sp = sp;
            if (state == cpu_Done || state == cpu_Crashed) {
                say("ERR the simulated CPU stopped (state %d)", state);
                _exit(3);
            }
        }
        service_uart();
        service_stdin();
        /* Real-time pacing: never run ahead of the wall clock. */
        uint64_t ahead_of = wall_base_us + sim_us();
        uint64_t now = mono_us();
        if (ahead_of > now + 200)
            usleep((useconds_t)(ahead_of - now));
    }
    /* Peak SRAM: static data up to __heap_start, plus the deepest stack seen. */
    if (heap_start && min_sp != 0xFFFF)
        say("SRAM static %u stack %u free %d", heap_start - 0x100, avr->ramend - min_sp,
            (int)min_sp - (int)heap_start);
    fflush(report);
    _exit(0);
}
