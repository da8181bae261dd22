# Board firmware, its host-side tests, fuzzer and simulator harness.
#
#   make                 firmware ELF + HEX for an Arduino Uno, prints avr-size, checks the budget
#   make test            host unit tests of the protocol/safety core (ASan + UBSan)
#   make fuzz            build the libFuzzer target;  make fuzz-run FUZZ_RUNS=1000000
#   make sim             simavr hardware-in-the-loop harness (sim/harness.c)
#   make hostlib         the core as a shared library (ctypes differential tests)
#   make flash PORT=/dev/ttyACM0    upload with avrdude through the Uno's bootloader
#   make clean
#
# Everything goes to $(BUILD) (default ./build), so parallel builds can use their own.
# Only Debian packages are needed: see .ci/apt-packages.txt.

BUILD ?= build
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
MCU := atmega328p
F_CPU := 16000000L
PORT ?= /dev/ttyACM0
FUZZ_RUNS ?= 1000000
FUZZ_JOBS ?= 2
FUZZ_MAX_LEN ?= 128
# Budget from issue 6: at most 60 % of the flash and 50 % of the SRAM.
FLASH_BUDGET_PCT ?= 60
SRAM_BUDGET_PCT ?= 50

AVR_CC := avr-gcc
AVR_CXX := avr-g++
AVR_OBJCOPY := avr-objcopy
AVR_SIZE := avr-size
HOST_CC ?= cc
FUZZ_CC ?= clang

SKETCH := arduino
ELF := $(BUILD)/$(SKETCH).elf
HEX := $(BUILD)/$(SKETCH).hex

CORE_DIR := $(ARDUINO_DIR)/cores/arduino
WIRE_DIR := $(ARDUINO_DIR)/libraries/Wire/src
INCLUDES := -I$(CORE_DIR) -I$(ARDUINO_DIR)/variants/standard -I$(WIRE_DIR) -I$(WIRE_DIR)/utility

# Flags as in the core's platform.txt.  gcc-avr 5.4 needs DECIMAL_DIG for WString.cpp.
AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
	-Os -g -ffunction-sections -fdata-sections -flto -MMD -MP
AVR_CFLAGS := $(AVR_FLAGS) -std=gnu11
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics \
	-DDECIMAL_DIG=__DECIMAL_DIG__
VENDOR_WARN := -w
OWN_WARN := -Wall -Wextra
AVR_LDFLAGS := -mmcu=$(MCU) -Os -g -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_C := $(wildcard $(CORE_DIR)/*.c) $(WIRE_DIR)/utility/twi.c
CORE_CXX := $(wildcard $(CORE_DIR)/*.cpp) $(WIRE_DIR)/Wire.cpp
CORE_S := $(wildcard $(CORE_DIR)/*.S)
OWN_CORE_C := src/crc16.c src/frame.c src/safety.c
OWN_CXX := claws.cpp imu.cpp link.cpp system.cpp
HEADERS := config.h protocol.h $(wildcard src/*.h) $(wildcard *.h)

VENDOR_OBJ := $(patsubst $(ARDUINO_DIR)/%,$(BUILD)/avr/vendor/%.o,$(CORE_C) $(CORE_CXX) $(CORE_S))
OWN_OBJ := $(patsubst %,$(BUILD)/avr/own/%.o,$(OWN_CORE_C) $(OWN_CXX) $(SKETCH).ino)

HOST_CFLAGS := -std=c11 -g -O1 -Wall -Wextra -Werror -Wshadow -Wconversion -Wno-sign-conversion
SANITIZE := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer

.PHONY: all size test fuzz fuzz-run sim hostlib flash clean
.DELETE_ON_ERROR:

all: $(HEX) size

$(BUILD)/avr/vendor/%.c.o: $(ARDUINO_DIR)/%.c
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_CFLAGS) $(VENDOR_WARN) $(INCLUDES) -c $< -o $@

$(BUILD)/avr/vendor/%.cpp.o: $(ARDUINO_DIR)/%.cpp
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) -fpermissive $(VENDOR_WARN) $(INCLUDES) -c $< -o $@

$(BUILD)/avr/vendor/%.S.o: $(ARDUINO_DIR)/%.S
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_FLAGS) -x assembler-with-cpp $(INCLUDES) -c $< -o $@

$(BUILD)/avr/own/%.c.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(AVR_CC) $(AVR_CFLAGS) $(OWN_WARN) $(INCLUDES) -c $< -o $@

$(BUILD)/avr/own/%.cpp.o: %.cpp $(HEADERS)
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) $(OWN_WARN) $(INCLUDES) -c $< -o $@

$(BUILD)/avr/own/$(SKETCH).ino.o: $(SKETCH).ino $(HEADERS)
	@mkdir -p $(dir $@)
	$(AVR_CXX) $(AVR_CXXFLAGS) $(OWN_WARN) $(INCLUDES) -x c++ -include Arduino.h -c $< -o $@

$(ELF): $(OWN_OBJ) $(VENDOR_OBJ)
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $^ -lm

$(HEX): $(ELF)
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

# Prints the sizes and fails when the firmware is over budget.
size: $(ELF)
	@$(AVR_SIZE) -C --mcu=$(MCU) $< | tee $(BUILD)/size.txt
	@awk -v fb=$(FLASH_BUDGET_PCT) -v sb=$(SRAM_BUDGET_PCT) ' \
	  /^Program:/ { p = $$4; gsub(/[(%]/, "", p) } \
	  /^Data:/ { d = $$4; gsub(/[(%]/, "", d) } \
	  END { printf "budget: flash %s%% (max %s%%), SRAM %s%% (max %s%%)\n", p, fb, d, sb; \
	        if (p + 0 > fb || d + 0 > sb) { print "over budget"; exit 1 } }' $(BUILD)/size.txt

# ---- host side ---------------------------------------------------------------

$(BUILD)/host/test_core: test/test_core.c $(OWN_CORE_C) $(HEADERS)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) $(SANITIZE) -o $@ test/test_core.c $(OWN_CORE_C)

test: $(BUILD)/host/test_core
	$<

$(BUILD)/host/libboardcore.so: test/core_shim.c $(OWN_CORE_C) $(HEADERS)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -O2 -shared -fPIC -o $@ test/core_shim.c $(OWN_CORE_C)

hostlib: $(BUILD)/host/libboardcore.so

$(BUILD)/fuzz/fuzz_core: fuzz/fuzz_core.c $(OWN_CORE_C) $(HEADERS)
	@mkdir -p $(dir $@)
	$(FUZZ_CC) $(HOST_CFLAGS) -O2 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	  -o $@ fuzz/fuzz_core.c $(OWN_CORE_C)

fuzz: $(BUILD)/fuzz/fuzz_core

# Bounded run for CI: FUZZ_JOBS processes with fixed seeds share FUZZ_RUNS inputs; the
# corpora, logs and any crash file stay in $(BUILD)/fuzz.  Fails if any process failed.
fuzz-run: $(BUILD)/fuzz/fuzz_core
	@cd $(BUILD)/fuzz && pids="" && for j in $$(seq 1 $(FUZZ_JOBS)); do \
	  mkdir -p corpus$$j && \
	  ./fuzz_core -runs=$$(( $(FUZZ_RUNS) / $(FUZZ_JOBS) )) -seed=$$j -max_len=$(FUZZ_MAX_LEN) \
	    -print_final_stats=1 -artifact_prefix=$$PWD/ corpus$$j $(CURDIR)/fuzz/seeds \
	    > job$$j.log 2>&1 & pids="$$pids $$!"; done; \
	status=0; for p in $$pids; do wait $$p || status=1; done; \
	for j in $$(seq 1 $(FUZZ_JOBS)); do grep -E "^Done|^stat::number_of_executed_units|^stat::average_exec" job$$j.log | sed "s/^/job $$j: /"; done; \
	if [ $$status -ne 0 ]; then cat job*.log | grep -E "violated|ERROR|SUMMARY|crash-" ; echo "fuzzing FAILED"; exit 1; fi; \
	echo "fuzzing passed: $(FUZZ_RUNS) inputs, no crash, no property violated"

$(BUILD)/sim/harness: sim/harness.c
	@mkdir -p $(dir $@)
	$(HOST_CC) -std=gnu11 -O2 -g -Wall -Wextra -Werror $$(pkg-config --cflags simavr) -o $@ $< \
	  $$(pkg-config --libs --static simavr) -lpthread

sim: $(BUILD)/sim/harness

# ---- hardware ----------------------------------------------------------------

flash: $(HEX)
	avrdude -c arduino -p $(MCU) -P $(PORT) -b 115200 -D -U flash:w:$(HEX):i

clean:
	rm -rf $(BUILD)

-include $(shell find $(BUILD)/avr -name '*.d' 2>/dev/null)
