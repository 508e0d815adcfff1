# firmware/ - the local unit in C99, one source for two targets.
#
#   make [all]      host + m0
#   make host       build/libunit.so (ctypes harness) and build/host/selftest
#   make host-asan  build/asan/selftest and build/asan/libunit.so with -fsanitize=address,undefined
#                   (abort on any finding; the library needs libasan preloaded, see tools/fwharness.py)
#   make m0         Cortex-M0 images for QEMU's microbit (nRF51): m0/selftest.elf, m0/unit.elf, m0/core.elf,
#                   and build/unit-m0.elf, build/core-m0.elf linking to the last two
#   make size       flash and RAM of the M0 unit (stack measured), the SLCAN link listed apart
#   make clean
#
# Options: N_MAX=4 (largest plant order, default 4; outputs go to build/n<N_MAX>/ unless 4),
# BUILD=dir, GAINSET=doc.json and SETPOINT_Q=int (a gain set and its set-point, Q16 ADC counts
# from adc_zero as contract.scaling.setpoint_q makes it, compiled into unit.elf),
# SIZE_FLAGS=--json (size as one JSON object).

N_MAX ?= 4
BUILD ?= build$(if $(filter-out 4,$(N_MAX)),/n$(N_MAX))
HOST_CC ?= gcc
ARM_CC ?= arm-none-eabi-gcc
ARM_SIZE ?= arm-none-eabi-size
ARM_OBJDUMP ?= arm-none-eabi-objdump
PYTHON ?= python3
GAINSET ?=
SETPOINT_Q ?= 0

WARN := -std=c99 -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion -Wno-sign-conversion
DEFS := -DN_MAX=$(N_MAX) -Iinclude
CORE := src/fixed.c src/loop.c src/e2e.c src/frames.c
APP := src/app.c src/unit_stage.c
SELFTEST := src/selftest.c
SLCAN := src/slcan.c
SDO := src/sdo.c

HOST_CFLAGS := $(WARN) $(DEFS) -O2 -g
ASAN_FLAGS := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
# -Os tuned for size, each flag measured on core.elf (docs/firmware.md, Footprint). -flto: the images are
# linked as one unit (inlining and constant propagation across files); the stack is then measured at the
# link, where the code is made (-fstack-usage -fcallgraph-info=su with one partition: <image>.ltrans0.ltrans.ci)
M0_SIZE_FLAGS := -fno-tree-forwprop -fno-inline-small-functions -fipa-pta -fno-ipa-cp -fno-tree-dominator-opts \
                 -fno-strict-aliasing -fno-expensive-optimizations -fno-move-loop-invariants -fno-tree-loop-im \
                 -fno-tree-scev-cprop
M0_ARCH := -mcpu=cortex-m0 -mthumb -mfloat-abi=soft
M0_BASE := $(WARN) $(DEFS) $(M0_ARCH) -Os $(M0_SIZE_FLAGS) -g -ffreestanding -ffunction-sections -fdata-sections
M0_LTO := -flto -flto-partition=one
M0_CFLAGS := $(M0_BASE) $(M0_LTO)
# memcpy/memset outside LTO (GCC may emit calls to them after the link-time symbols are resolved)
M0_CFLAGS_NOLTO := $(M0_BASE) -fno-lto -fstack-usage -fcallgraph-info=su
M0_LDFLAGS := $(M0_BASE) $(M0_LTO) -fstack-usage -fcallgraph-info=su -nostartfiles -nostdlib -T m0/nrf51.ld \
              -Wl,--gc-sections -Wl,--no-warn-rwx-segments
M0_PLATFORM := m0/startup.c m0/libc_min.c

.PHONY: all host host-asan m0 size clean FORCE
.SECONDARY:
all: host m0

host: $(BUILD)/libunit.so $(BUILD)/host/selftest
host-asan: $(BUILD)/asan/selftest $(BUILD)/asan/libunit.so
m0: $(BUILD)/m0/selftest.elf $(BUILD)/m0/unit.elf $(BUILD)/m0/core.elf $(BUILD)/unit-m0.elf $(BUILD)/core-m0.elf

# the unit image and its core by the names the docs give (supervisor bench --firmware build/unit-m0.elf)
$(BUILD)/unit-m0.elf: $(BUILD)/m0/unit.elf
	ln -sfn m0/unit.elf $@
$(BUILD)/core-m0.elf: $(BUILD)/m0/core.elf
	ln -sfn m0/core.elf $@

$(BUILD)/libunit.so: $(CORE) $(APP) $(SLCAN) $(SDO) host/abi.c $(wildcard include/*.h) | $(BUILD)/
	$(HOST_CC) $(HOST_CFLAGS) -ffreestanding -fPIC -shared -Wl,-Bsymbolic -o $@ $(CORE) $(APP) $(SLCAN) $(SDO) host/abi.c

$(BUILD)/host/selftest: $(CORE) $(APP) $(SELFTEST) host/io_host.c $(wildcard include/*.h) | $(BUILD)/host/
	$(HOST_CC) $(HOST_CFLAGS) -o $@ $(CORE) $(APP) $(SELFTEST) host/io_host.c

$(BUILD)/asan/libunit.so: $(CORE) $(APP) $(SLCAN) $(SDO) host/abi.c $(wildcard include/*.h) | $(BUILD)/asan/
	$(HOST_CC) $(HOST_CFLAGS) $(ASAN_FLAGS) -fPIC -shared -o $@ $(CORE) $(APP) $(SLCAN) $(SDO) host/abi.c

$(BUILD)/asan/selftest: $(CORE) $(APP) $(SELFTEST) host/io_host.c $(wildcard include/*.h) | $(BUILD)/asan/
	$(HOST_CC) $(HOST_CFLAGS) $(ASAN_FLAGS) -o $@ $(CORE) $(APP) $(SELFTEST) host/io_host.c

# M0: one object per source, per image kind (stack-usage files beside each object)
$(BUILD)/m0/obj/%.o: %.c $(wildcard include/*.h) $(wildcard m0/*.h) | $(BUILD)/m0/obj/src/ $(BUILD)/m0/obj/m0/
	$(ARM_CC) $(M0_CFLAGS) -c -o $@ $<

$(BUILD)/m0/obj/m0/libc_min.o: m0/libc_min.c | $(BUILD)/m0/obj/m0/
	$(ARM_CC) $(M0_CFLAGS_NOLTO) -c -o $@ $<

# the built-in gain set outside LTO too, as a configuration block linked apart: the code weighed is the
# same with or without one (with -flto a NULL set would fold the boot path away: 88 B)
$(BUILD)/m0/obj/gainset_default.o: $(BUILD)/m0/gainset_default.c include/gainset.h
	$(ARM_CC) $(M0_CFLAGS_NOLTO) -c -o $@ $<

# regenerated on every run, rewritten only when GAINSET or SETPOINT_Q changed what it holds
$(BUILD)/m0/gainset_default.c: FORCE | $(BUILD)/m0/
	$(PYTHON) tools/gainset_c.py --setpoint-q $(SETPOINT_Q) --out $@ $(GAINSET)

m0obj = $(patsubst %.c,$(BUILD)/m0/obj/%.o,$(1))
SELFTEST_OBJS := $(call m0obj,$(CORE) $(APP) $(SELFTEST) $(M0_PLATFORM) m0/io_m0.c m0/uart.c m0/main_selftest.c)
UNIT_OBJS := $(call m0obj,$(CORE) $(APP) $(SDO) $(M0_PLATFORM) m0/main_unit.c m0/timer.c $(SLCAN) m0/uart.c m0/canlink_slcan.c) \
             $(BUILD)/m0/obj/gainset_default.o
CORE_OBJS := $(call m0obj,$(CORE) $(APP) $(SDO) $(M0_PLATFORM) m0/main_unit.c m0/timer.c m0/canlink_none.c) \
             $(BUILD)/m0/obj/gainset_default.o

$(BUILD)/m0/selftest.elf: $(SELFTEST_OBJS) m0/nrf51.ld
	rm -f $@.ltrans*
	$(ARM_CC) $(M0_LDFLAGS) -Wl,-Map=$(@:.elf=.map) -o $@ $(SELFTEST_OBJS) -lgcc
$(BUILD)/m0/unit.elf: $(UNIT_OBJS) m0/nrf51.ld
	rm -f $@.ltrans*
	$(ARM_CC) $(M0_LDFLAGS) -Wl,-Map=$(@:.elf=.map) -o $@ $(UNIT_OBJS) -lgcc
$(BUILD)/m0/core.elf: $(CORE_OBJS) m0/nrf51.ld
	rm -f $@.ltrans*
	$(ARM_CC) $(M0_LDFLAGS) -Wl,-Map=$(@:.elf=.map) -o $@ $(CORE_OBJS) -lgcc

# the budget (the paper's chip: 4 KiB flash, 1 KiB RAM) applies to the unit core at N_MAX = 4
BUDGET := $(if $(filter 4,$(N_MAX)),--budget-flash 4096 --budget-ram 1024)
size: m0
	$(PYTHON) tools/size.py --size $(ARM_SIZE) --objdump $(ARM_OBJDUMP) --n-max $(N_MAX) $(BUDGET) \
	    --core $(BUILD)/m0/core.elf --core-objs "$(CORE_OBJS)" --unit $(BUILD)/m0/unit.elf --unit-objs "$(UNIT_OBJS)" $(SIZE_FLAGS)

%/:
	mkdir -p $@

clean:
	rm -rf build

# make print-VAR: the value of a variable (the tests read the object lists of the images)
print-%:
	@echo $($*)
