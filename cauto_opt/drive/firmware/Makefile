# Servo board firmware (ATmega328P, 16 MHz: Arduino Uno/Nano) with the Debian toolchain
# (apt-get install gcc-avr avr-libc binutils-avr avrdude).
#
#   make                          -> $(OUT)/servo_board.hex and .elf, prints flash/RAM use
#   make OUT=/tmp/fw LINK_TIMEOUT_MS=1000
#   make OUT=/tmp/fw LOADCELLS_PROBED=0   (no load cells: no 120 ms search for them at boot)
#   make OUT=/tmp/fw LOADCELL_DETECT_MS=450   (load cells at 10 SPS: a longer search at boot)
#   make flash PORT=/dev/ttyACM0  (Uno/Optiboot; old Nano bootloader: AVRDUDE_BAUD=57600)
#
# Out-of-tree builds leave this directory untouched (it may be read-only package data).
# protocol_consts.h is generated from cauto_opt/drive/protocol.py (cauto-opt firmware header --write).

MCU ?= atmega328p
F_CPU ?= 16000000UL
LINK_TIMEOUT_MS ?= 500
LOADCELLS_PROBED ?= 4
LOADCELL_DETECT_MS ?= 120
OUT ?= build
PORT ?= /dev/ttyACM0
PROGRAMMER ?= arduino
AVRDUDE_BAUD ?= 115200

CC = avr-gcc
OBJCOPY = avr-objcopy
SIZE = avr-size
CFLAGS = -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DLINK_TIMEOUT_MS=$(LINK_TIMEOUT_MS) -DLOADCELLS_PROBED=$(LOADCELLS_PROBED) -DLOADCELL_DETECT_MS=$(LOADCELL_DETECT_MS)u -Os -std=gnu11 \
         -Wall -Wextra -Werror -ffunction-sections -fdata-sections
LDFLAGS = -mmcu=$(MCU) -Wl,--gc-sections
SRC = main.c link.c pwm.c clock.c twi.c mpu6050.c ina219.c hx711.c sense.c
HDR = config.h link.h pwm.h protocol_consts.h clock.h twi.h mpu6050.h ina219.h hx711.h sense.h

.PHONY: all size flash clean FORCE

all: $(OUT)/servo_board.hex size

# Always relinked (a second or so): the options (LINK_TIMEOUT_MS ...) are not tracked otherwise.
$(OUT)/servo_board.elf: $(SRC) $(HDR) FORCE
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS) -o $@ $(SRC) $(LDFLAGS)

$(OUT)/servo_board.hex: $(OUT)/servo_board.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

size: $(OUT)/servo_board.elf
	$(SIZE) -A $<

flash: $(OUT)/servo_board.hex
	avrdude -p $(MCU) -c $(PROGRAMMER) -P $(PORT) -b $(AVRDUDE_BAUD) -D -U flash:w:$<:i

clean:
	rm -f $(OUT)/servo_board.elf $(OUT)/servo_board.hex

FORCE:
