/* Board configuration of the servo firmware (ATmega328P at 16 MHz: Arduino Uno / Nano).
 * Every value can be overridden on the compiler command line (-DNAME=VALUE), e.g.
 *   make LINK_TIMEOUT_MS=1000
 */
#ifndef CONFIG_H
#define CONFIG_H

#ifndef F_CPU
#define F_CPU 16000000UL
#endif

/* Number of servo outputs. Servo i (1-based) is on PORTD bit SERVO_FIRST_BIT + i - 1:
 * servo 1..4 = PD4..PD7 = Arduino pins D4..D7 (D2/D3, the external interrupt pins, stay free). */
#define N_CHANNELS 4
#define SERVO_FIRST_BIT 4

/* Status LED: PB5 = Arduino D13 (the on-board LED). On while a session runs (handshake done),
 * off when idle or stopped by S, blinking (toggles every 200 ms, off first) after the link watchdog fired. */
#define LED_BIT 5

/* Absolute pulse range the board accepts in an L line [us] (the usual hobby-servo range). */
#define PULSE_ABS_MIN_US 500
#define PULSE_ABS_MAX_US 2500

/* Link watchdog: a session (after H) with no valid line for this long [ms] is stopped as if the
 * host had sent S: the last pulses are held (the torso keeps its pose under load) and every P is
 * refused (E <seq> STATE) until a new handshake. Checked at each 20 ms PWM frame: it fires between
 * LINK_TIMEOUT_MS and LINK_TIMEOUT_MS + 20 ms after the last valid line. */
#ifndef LINK_TIMEOUT_MS
#define LINK_TIMEOUT_MS 500
#endif

/* ---- Sensors (protocol version 3; see docs/protocol.md, "Sensor samples") ----
 * I2C (TWI, polled, never from an interrupt): SDA = A4 (PC4), SCL = A5 (PC5), 400 kHz. MPU-6050 at
 * 0x68, INA219 at 0x40 (addresses in protocol_consts.h). Every wait for the bus ends after
 * TWI_TIMEOUT_US: a bus held low, or a device stretching the clock for ever, times out. */
#ifndef TWI_HZ
#define TWI_HZ 400000UL
#endif
#ifndef TWI_TIMEOUT_US
#define TWI_TIMEOUT_US 1000u
#endif

/* HX711 load cells, one per tendon: cell i (1-based) has its PD_SCK on PORTB bit i - 1 (D8..D11)
 * and its DOUT on PORTC bit i - 1 (A0..A3, internal pull-up: an absent cell reads high). A cell
 * counts as fitted when its DOUT goes low (a conversion ready) within LOADCELL_DETECT_MS after
 * reset (120 ms: an HX711 at 80 SPS, RATE pin high, settles in 50 ms; for cells at 10 SPS, which
 * settle in 400 ms, build with LOADCELL_DETECT_MS=450); cells are announced as lc<k> for the first
 * k consecutive fitted ones. LOADCELLS_PROBED = 0
 * builds a board without load cells (no wait at boot). A cell with no conversion for
 * LOADCELL_SILENT_MS sends '-'. */
#ifndef LOADCELLS_PROBED
#define LOADCELLS_PROBED 4
#endif
#ifndef LOADCELL_DETECT_MS
#define LOADCELL_DETECT_MS 120u
#endif
#define LOADCELL_SILENT_MS 200u
/* The MPU-6050 answers 100 ms after power-up at the latest (datasheet: start-up time). */
#define IMU_STARTUP_MS 100u

/* Timer1 with prescaler 8: 0.5 us per tick. */
#define TIMER1_PRESCALER 8UL
#define TICKS_PER_US (F_CPU / TIMER1_PRESCALER / 1000000UL)

#endif
