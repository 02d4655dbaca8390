# SMA actuator board: reference firmware (ATmega328P @ 16 MHz), host unit tests of its
# portable core, and the simavr hardware-in-the-loop harness.
#
#   make            firmware ELF + HEX in $(BUILD), prints flash and RAM use (budget:
#                   flash < 24 KB, RAM < 1.5 KB; the build fails above it)
#   make test       host unit tests of core/ (host gcc), run
#   make harness    the simavr harness (hil/harness.c, libsimavr + libsimavrparts)
#   make flash      avrdude -c arduino -p m328p -P $(PORT) -b 115200 (Uno bootloader)
#   make clean
#
# Toolchain (Debian/Ubuntu): apt-get install gcc-avr avr-libc simavr libsimavr-dev
# libsimavrparts1 (the workspace's `make setup` does it where it runs as root).
# Output goes to $(BUILD) only (default: the workspace's build/firmware, ignored by git).

FW_DIR := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
BUILD ?= $(abspath $(FW_DIR)/../../../build/firmware)
PORT ?= /dev/ttyACM0

AVR_CC ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE ?= avr-size
MCU := atmega328p
F_CPU := 16000000UL
CC ?= cc

CORE_SRC := $(FW_DIR)core/sma_proto.c $(FW_DIR)core/sma_board.c
CORE_HDR := $(wildcard $(FW_DIR)core/*.h)
AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -std=gnu99 -Os -Wall -Wextra -Werror \
  -ffunction-sections -fdata-sections -fshort-enums $(CFLAGS_EXTRA)
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections -Wl,-u,vfprintf -lm
# simavr's .pc files name libelf's, which Debian's libsimavr-dev does not pull in: plain flags
SIMAVR_CFLAGS ?= -I/usr/include/simavr -I/usr/include/simavr/parts
SIMAVR_LIBS ?= -lsimavr -lsimavrparts -lpthread -lutil
HOST_CFLAGS := -std=c99 -O2 -g -Wall -Wextra -Werror -I$(FW_DIR)core $(CFLAGS_EXTRA)

ELF := $(BUILD)/sma_board.elf
HEX := $(BUILD)/sma_board.hex
TEST_BIN := $(BUILD)/test_core
HARNESS := $(BUILD)/sma_hil_harness

FLASH_BUDGET := 24576
RAM_BUDGET := 1536

.PHONY: all firmware test harness flash size clean

all: firmware

firmware: $(HEX)

$(ELF): $(FW_DIR)avr/main.c $(CORE_SRC) $(CORE_HDR) $(FW_DIR)Makefile
	@mkdir -p $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) -o $@ $(FW_DIR)avr/main.c $(CORE_SRC) -lm
	@$(MAKE) --no-print-directory -f $(FW_DIR)Makefile size BUILD=$(BUILD)

$(HEX): $(ELF)
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

# flash = .text + .data; RAM = .data + .bss (+ .noinit); stack comes on top of RAM
size: $(ELF)
	@set -e; eval $$($(AVR_SIZE) -A $(ELF) | awk \
	  '$$1==".text"{t=$$2} $$1==".data"{d=$$2} $$1==".bss"{b=$$2} $$1==".noinit"{n=$$2} \
	   END{printf "T=%d D=%d B=%d N=%d", t, d, b, n}'); \
	flash=$$((T + D)); ram=$$((D + B + N)); \
	echo "firmware: flash $$flash bytes of 32768 (budget $(FLASH_BUDGET)), RAM $$ram bytes of 2048 (budget $(RAM_BUDGET)), stack not included"; \
	if [ $$flash -ge $(FLASH_BUDGET) ] || [ $$ram -ge $(RAM_BUDGET) ]; then \
	  echo "firmware: over budget" >&2; exit 1; fi

$(TEST_BIN): $(FW_DIR)test/test_core.c $(CORE_SRC) $(CORE_HDR) $(FW_DIR)Makefile
	@mkdir -p $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ $(FW_DIR)test/test_core.c $(CORE_SRC) -lm

test: $(TEST_BIN)
	$(TEST_BIN)

$(HARNESS): $(FW_DIR)hil/harness.c $(FW_DIR)Makefile
	@mkdir -p $(BUILD)
	$(CC) -std=gnu99 -O2 -g -Wall -Wextra -Werror $(SIMAVR_CFLAGS) \
	  -o $@ $(FW_DIR)hil/harness.c $(SIMAVR_LIBS)

harness: $(HARNESS)

flash: $(HEX)
	avrdude -c arduino -p m328p -P $(PORT) -b 115200 -U flash:w:$(HEX):i

clean:
	rm -rf $(BUILD)
