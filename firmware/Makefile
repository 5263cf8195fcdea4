# The node firmware: the DWM1001 image (cross, Debian's gcc-arm-none-eabi + newlib), node-host
# (the same code on POSIX over the DW1000 register model), the C tests and the fuzzers.
#
#   make -C firmware            # all of it
#   make -C firmware cross      # build/firmware/node-dwm1001.elf, .hex, the size report
#   make -C firmware host tests # node-host, the unit tests, the codec tool
#   make -C firmware fuzz       # the libFuzzer targets (clang with -fsanitize=fuzzer)
#
# The top-level `make firmware` installs the toolchain when missing and runs `all`. Each flavour
# compiles its objects once into $(BUILD)/obj/<flavour>/.

BUILD ?= ../build/firmware
HOST_CC ?= gcc
CROSS ?= arm-none-eabi-
CLANG ?= clang

# Flash and RAM the image may take (issue 29: at most 64 KB and 32 KB of the nRF52832's 512/64).
FLASH_LIMIT_BYTES := 65536
RAM_LIMIT_BYTES := 32768

WARN := -Wall -Wextra -Werror -Wshadow -Wstrict-prototypes -Wmissing-prototypes -Wno-missing-field-initializers
CSTD := -std=c11
INCLUDES := -Iproto -Inode -Idw1000 -Ihal/host -Itests

PROTO_SRC := proto/crc.c proto/frame.c proto/msg.c
CORE_SRC := $(PROTO_SRC) node/node.c node/outbox.c dw1000/dw1000.c dw1000/radio.c
HOST_SRC := hal/host/dw1000_model.c hal/host/recording.c hal/host/air.c hal/host/board_host.c
NRF_SRC := hal/nrf52832/startup.c hal/nrf52832/board_dwm1001.c hal/nrf52832/uarte.c hal/nrf52832/main.c
HEADERS := $(wildcard proto/*.h node/*.h dw1000/*.h hal/host/*.h hal/nrf52832/*.h tests/*.h)

obj = $(patsubst %.c,$(BUILD)/obj/$(1)/%.o,$(2))

# -- the DWM1001 image -----------------------------------------------------------------------
CPU := -mcpu=cortex-m4 -mthumb -mfloat-abi=soft
CROSS_CFLAGS := $(CSTD) $(WARN) $(CPU) -Os -g -ffreestanding -ffunction-sections -fdata-sections \
	-Iproto -Inode -Idw1000 -Ihal/nrf52832
CROSS_LDFLAGS := $(CPU) -nostartfiles --specs=nano.specs --specs=nosys.specs -Wl,--gc-sections \
	-Wl,-T,hal/nrf52832/nrf52832.ld -Wl,-Map,$(BUILD)/node-dwm1001.map

ELF := $(BUILD)/node-dwm1001.elf
HEX := $(BUILD)/node-dwm1001.hex
SIZE_REPORT := $(BUILD)/size.txt

cross: $(HEX) $(SIZE_REPORT)

$(BUILD)/obj/cross/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(CROSS)gcc $(CROSS_CFLAGS) -c $< -o $@

$(ELF): $(call obj,cross,$(CORE_SRC) $(NRF_SRC)) hal/nrf52832/nrf52832.ld
	$(CROSS)gcc $(filter %.o,$^) $(CROSS_LDFLAGS) -o $@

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

# -- node-host ---------------------------------------------------------------------------------
HOST_CFLAGS := $(CSTD) $(WARN) -O2 -g $(INCLUDES)
NODE_HOST := $(BUILD)/node-host

host: $(NODE_HOST)

$(BUILD)/obj/host/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(HOST_CFLAGS) -c $< -o $@

$(NODE_HOST): $(call obj,host,$(CORE_SRC) $(HOST_SRC) hal/host/main.c)
	$(HOST_CC) $^ -o $@

# -- tests: the same sources with AddressSanitizer and UBSan ---------------------------------
SAN := -fsanitize=address,undefined -fno-sanitize-recover=all
TEST_CFLAGS := $(CSTD) $(WARN) -O1 -g $(SAN) $(INCLUDES)
TESTS := $(BUILD)/test_proto $(BUILD)/test_node $(BUILD)/test_driver $(BUILD)/codec_tool

tests: $(TESTS)

$(BUILD)/obj/test/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(HOST_CC) $(TEST_CFLAGS) -c $< -o $@

$(BUILD)/test_proto $(BUILD)/codec_tool: $(BUILD)/%: $(call obj,test,tests/%.c $(PROTO_SRC))
	$(HOST_CC) $(SAN) $^ -o $@

$(BUILD)/test_node $(BUILD)/test_driver: $(BUILD)/%: $(call obj,test,tests/%.c tests/rig.c $(CORE_SRC) $(HOST_SRC))
	$(HOST_CC) $(SAN) $^ -o $@

# -- the fuzzers, libFuzzer + ASan + UBSan: the frame decoder and message layer alone (fuzz_decoder),
# and the node with its driver and the register model behind the decoder (fuzz_node). Coverage
# feedback comes from the code under test; the model, the rig and the CRC tables run sanitized but
# uninstrumented, so the fuzzer spends its time where there is something to find.
FUZZ := $(BUILD)/fuzz_decoder $(BUILD)/fuzz_node
FUZZ_CFLAGS := $(CSTD) $(WARN) -O2 -g -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all $(INCLUDES)
PLAIN_CFLAGS := $(CSTD) $(WARN) -O2 -g $(SAN) $(INCLUDES)
UNINSTRUMENTED := proto/crc.c tests/rig.c $(HOST_SRC)

fuzz: $(FUZZ)

$(BUILD)/obj/fuzz/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(CLANG) $(FUZZ_CFLAGS) -c $< -o $@

$(BUILD)/obj/plain/%.o: %.c $(HEADERS)
	@mkdir -p $(dir $@)
	$(CLANG) $(PLAIN_CFLAGS) -c $< -o $@

$(BUILD)/fuzz_decoder: $(call obj,fuzz,tests/fuzz_decoder.c proto/frame.c proto/msg.c) $(call obj,plain,proto/crc.c)
	$(CLANG) -fsanitize=fuzzer,address,undefined $^ -o $@

$(BUILD)/fuzz_node: $(call obj,fuzz,tests/fuzz_node.c $(filter-out $(UNINSTRUMENTED),$(CORE_SRC))) \
		$(call obj,plain,$(UNINSTRUMENTED))
	$(CLANG) -fsanitize=fuzzer,address,undefined $^ -o $@

all: cross host tests fuzz

clean:
	rm -rf $(BUILD)

.PHONY: all cross host tests fuzz clean
.DEFAULT_GOAL := all
