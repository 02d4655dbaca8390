/* Board constants of the SMA actuator reference firmware (hardware: WIRING.md).
 * Every one can be overridden at build time: make CFLAGS_EXTRA=-DV_MAX=0.9 ...
 * Portable: no AVR headers (the host tests include it). Units: V, A, ohm, ms. */
#ifndef SMA_BOARD_CONFIG_H
#define SMA_BOARD_CONFIG_H

#ifndef BOARD_ID
#define BOARD_ID "uno-atmega328p"       /* $I board word */
#endif
#ifndef FIRMWARE_ID
#define FIRMWARE_ID "sma-fw-1.0"        /* $I firmware word */
#endif
#ifndef V_MAX
#define V_MAX 1.0f                      /* largest accepted command [V] (MODEL.md V_SAT) */
#endif
#ifndef PERIOD_US
#define PERIOD_US 5000u                 /* sample period [us]: 5 ticks of the 1 kHz timer */
#endif
#define MS_PER_TICK (PERIOD_US / 1000u)
#ifndef PWM_TOP
#define PWM_TOP 7999u                   /* Timer1 ICR1: 16 MHz / 8000 = 2 kHz PWM */
#endif
#ifndef ADC_VREF
#define ADC_VREF 5.0f                   /* AVCC reference [V] */
#endif
#ifndef SUPPLY_DIVIDER
#define SUPPLY_DIVIDER 2.0f             /* ADC2 sees V_supply / SUPPLY_DIVIDER (10k:10k) */
#endif
#ifndef SHUNT_V_PER_A
#define SHUNT_V_PER_A 1.0f              /* ADC1: 10 mohm shunt x gain 100 (INA180A3) [V/A] */
#endif
#ifndef I_LIMIT
#define I_LIMIT 6.0f                    /* equivalent (rms) current that trips OVERCURRENT [A] */
#endif
#ifndef OC_HOLD_TICKS
#define OC_HOLD_TICKS 200u              /* output held off this long after an overcurrent */
#endif
#ifndef SENSOR_RAIL_LO
#define SENSOR_RAIL_LO 4u               /* ADC0 reading <= this (of 1023): sensor fault */
#endif
#ifndef SENSOR_RAIL_HI
#define SENSOR_RAIL_HI 1019u            /* ADC0 reading >= this: sensor fault */
#endif
/* default two-point calibration of the strain sensor (until $C cal* is stored):
 * 0.5 V at strain 0 and 4.5 V at strain 0.08, in 1/16 LSB and ppm (1e-6 strain) */
#ifndef CAL_DEFAULT_A0
#define CAL_DEFAULT_A0 1638u
#endif
#ifndef CAL_DEFAULT_P0
#define CAL_DEFAULT_P0 0ul
#endif
#ifndef CAL_DEFAULT_A1
#define CAL_DEFAULT_A1 14746u
#endif
#ifndef CAL_DEFAULT_P1
#define CAL_DEFAULT_P1 80000ul
#endif

#endif
