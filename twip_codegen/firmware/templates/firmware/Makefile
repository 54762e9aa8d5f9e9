# Firmware bundle for the QEMU mps2-an386 board (Cortex-M4F), written by `twip export`.
#   make          build app.elf (arm-none-eabi-gcc, hard float)
#   make run      run it in QEMU; the CSV rows go to stdout
#   make check    run it and compare with the host's expected.csv (tolerance in manifest.json)
#   make size     code and data sizes
#   make measure  instructions per controller call and per RK4 step (QEMU -icount shift=0)
CC      = arm-none-eabi-gcc
SIZE    = arm-none-eabi-size
QEMU    = qemu-system-arm
PYTHON  = python3
ARCH    = -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
CFLAGS  = $$(ARCH) -O2 -std=c99 -Wall -Wextra -Werror -ffunction-sections -fdata-sections -fstack-usage
LDFLAGS = $$(ARCH) --specs=rdimon.specs -nostartfiles -T mps2-an386.ld -Wl,--gc-sections
SOURCES = main.c startup.c
# The generated C, compiled once for app.elf and measure.elf (only main.c reads TWIP_MEASURE).
OBJECTS = $api.o $cas.o
QEMU_RUN = $$(QEMU) -M mps2-an386 -nographic -monitor none -serial none \
           -semihosting-config enable=on,target=native -icount shift=0 -kernel

.PHONY: all run check size measure clean

all: app.elf

%.o: %.c twip_config.h $api.h $cas.h
	$$(CC) $$(CFLAGS) -c $$< -o $$@

app.elf: $$(SOURCES) $$(OBJECTS) twip_config.h $api.h $cas.h mps2-an386.ld
	$$(CC) $$(CFLAGS) $$(SOURCES) $$(OBJECTS) $$(LDFLAGS) -lm -o $$@

measure.elf: $$(SOURCES) $$(OBJECTS) twip_config.h $api.h $cas.h mps2-an386.ld
	$$(CC) $$(CFLAGS) -DTWIP_MEASURE $$(SOURCES) $$(OBJECTS) $$(LDFLAGS) -lm -o $$@

run: app.elf
	@$$(QEMU_RUN) app.elf

check: app.elf
	$$(QEMU_RUN) app.elf > run.csv
	$$(PYTHON) check.py run.csv expected.csv

size: app.elf
	$$(SIZE) app.elf

measure: measure.elf
	@$$(QEMU_RUN) measure.elf

clean:
	rm -f *.elf run.csv *.su *.o
