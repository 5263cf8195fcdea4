# The node firmware: the DWM1001 image (cross, Debian's gcc-arm-none-eabi + newlib), node-host
# (the same code on POSIX over the DW1000 register model), the C tests and the fuzzer.
#
#   make -C firmware            # everything the toolchains present allow: see `all`
#   make -C firmware cross      # build/firmware/node-dwm1001.elf, .hex, the size report
#   make -C firmware host tests # node-host, the unit tests, the codec tool
#   make -C firmware fuzz       # the libFuzzer target (clang with -fsanitize=fuzzer)
#
# The top-level `make firmware` installs the toolchain when missing and runs `all`.

BUILD ?= ../build/firmware
HOST_CC ?= gcc
CROSS ?= arm-none-eabi-
CLANG ?= clang

# Flash and RAM the image may take (issue 29: at most 64 KB and 32 KB of the nRF52832's 512/64).
FLASH_LIMIT_BYTES := 65536
RAM_LIMIT_BYTES := 32768

WARN := -Wall -Wextra -Werror -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Wno-missing-field-initializers
CSTD := -std=c11
INCLUDES := -Iproto -Inode -Idw1000

CORE_SRC := proto/crc.c proto/frame.c proto/msg.c node/node.c node/outbox.c dw1000/dw1000.c dw1000/radio.c
HOST_SRC := hal/host/dw1000_model.c hal/host/recording.c hal/host/air.c hal/host/board_host.c
NRF_SRC := hal/nrf52832/startup.c hal/nrf52832/board_dwm1001.c hal/nrf52832/uarte.c hal/nrf52832/main.c
HEADERS := $(wildcard proto/*.h node/*.h dw1000/*.h hal/host/*.h hal/nrf52832/*.h tests/*.h)

# -- the DWM1001 image -----------------------------------------------------------------------
CPU := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft
CROSS_CFLAGS := $(CSTD) $(WARN) $(CPU) -Os -g -ffreestanding -ffunction-sections -fdata-sections \
	$(INCLUDES) -Ihal/nrf52832
CROSS_LDFLAGS := $(CPU) -nostartfiles --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections \
	-Wl,-T,hal/nrf52832/nrf52832.ld -Wl,-Map,$(BUILD)/node-dwm1001.map

ELF := $(BUILD)/node-dwm1001.elf
HEX := $(BUILD)/node-dwm1001.hex
SIZE_REPORT := $(BUILD)/size.txt

cross: $(HEX) $(SIZE_REPORT)

$(ELF): $(CORE_SRC) $(NRF_SRC) $(HEADERS) hal/nrf52832/nrf52832.ld | $(BUILD)
	$(CROSS)gcc $(CROSS_CFLAGS) $(CORE_SRC) $(NRF_SRC) $(CROSS_LDFLAGS) -o $@

$(HEX): $(ELF)
	$(CROSS)objcopy -O ihex $< $@

# flash = everything loaded into flash (.text with .rodata and the vectors, .ARM.exidx, the
# initial .data); RAM = .data + .bss + the stack.
$(SIZE_REPORT): $(ELF)
	@$(CROSS)size -A $< | awk -v flash_max=$(FLASH_LIMIT_BYTES) -v ram_max=$(RAM_LIMIT_BYTES) '\
	  $$1 == ".text" || $$1 == ".ARM.exidx" { flash += $$2 } \
	  $$1 == ".data" { flash += $$2; ram += $$2 } \
	  $$1 == ".bss" || $$1 == ".stack" { ram += $$2 } \
	  END { \
	    printf "node-dwm1001.elf: flash %d bytes (limit %d), RAM %d bytes (limit %d, stack included)\n", \
	      flash, flash_max, ram, ram_max; \
	    if (flash > flash_max || ram > ram_max) { print "size limit exceeded" > "/dev/stderr"; exit 1 } }' \
	  > $@.tmp && mv $@.tmp $@ && cat $@

# -- the host build ----------------------------------------------------------------------------
HOST_CFLAGS := $(CSTD) $(WARN) -O2 -g $(INCLUDES) -Ihal/host
NODE_HOST := $(BUILD)/node-host

host: $(NODE_HOST)

$(NODE_HOST): $(CORE_SRC) $(HOST_SRC) hal/host/main.c $(HEADERS) | $(BUILD)
	$(HOST_CC) $(HOST_CFLAGS) $(CORE_SRC) $(HOST_SRC) hal/host/main.c -o $@

# -- tests: the same sources with AddressSanitizer and UBSan ---------------------------------
TEST_CFLAGS := $(CSTD) $(WARN) -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all \
	$(INCLUDES) -Ihal/host -Itests
TESTS := $(BUILD)/test_proto $(BUILD)/test_node $(BUILD)/test_driver $(BUILD)/codec_tool

tests: $(TESTS)

$(BUILD)/test_proto: tests/test_proto.c tests/check.h proto/crc.c proto/frame.c proto/msg.c | $(BUILD)
	$(HOST_CC) $(TEST_CFLAGS) $(filter %.c,$^) -o $@

$(BUILD)/codec_tool: tests/codec_tool.c proto/crc.c proto/frame.c proto/msg.c $(HEADERS) | $(BUILD)
	$(HOST_CC) $(TEST_CFLAGS) $(filter %.c,$^) -o $@

$(BUILD)/test_node: tests/test_node.c tests/check.h tests/rig.c $(CORE_SRC) $(HOST_SRC) $(HEADERS) | $(BUILD)
	$(HOST_CC) $(TEST_CFLAGS) tests/test_node.c tests/rig.c $(CORE_SRC) $(HOST_SRC) -o $@

$(BUILD)/test_driver: tests/test_driver.c tests/check.h tests/rig.c $(CORE_SRC) $(HOST_SRC) $(HEADERS) | $(BUILD)
	$(HOST_CC) $(TEST_CFLAGS) tests/test_driver.c tests/rig.c $(CORE_SRC) $(HOST_SRC) -o $@

# -- the fuzzer: the frame decoder and the node behind it, libFuzzer + ASan + UBSan ---------------
FUZZ := $(BUILD)/fuzz_node
FUZZ_CFLAGS := $(CSTD) -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all $(WARN) \
	$(INCLUDES) -Ihal/host -Itests

fuzz: $(FUZZ)

# Coverage feedback comes from the firmware (decoder, node, driver); the model and the rig run
# sanitized but uninstrumented, so the fuzzer spends its time on the code under test.
FUZZ_HARNESS_CFLAGS := $(CSTD) -O1 -g -fsanitize=address,undefined -fno-sanitize-recover=all $(WARN) \
	$(INCLUDES) -Ihal/host -Itests
FUZZ_OBJ := $(BUILD)/fuzz-obj

$(FUZZ): tests/fuzz_node.c tests/rig.c $(CORE_SRC) $(HOST_SRC) $(HEADERS) | $(BUILD)
	mkdir -p $(FUZZ_OBJ)
	cd $(FUZZ_OBJ) && $(CLANG) $(FUZZ_HARNESS_CFLAGS:-I%=-I$(CURDIR)/%) -c $(addprefix $(CURDIR)/,tests/rig.c $(HOST_SRC))
	$(CLANG) $(FUZZ_CFLAGS) tests/fuzz_node.c $(CORE_SRC) $(FUZZ_OBJ)/*.o -o $@

all: cross host tests fuzz

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)

.PHONY: all cross host tests fuzz clean
.DEFAULT_GOAL := all
