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
SOURCES = main.c startup.c $api.c $cas.c
QEMU_RUN = $$(QEMU) -M mps2-an386 -nographic -monitor none -serial none \
           -semihosting-config enable=on,target=native -icount shift=0 -kernel

.PHONY: all run check size measure clean

all: app.elf

app.elf: $$(SOURCES) twip_config.h $api.h $cas.h mps2-an386.ld
	$$(CC) $$(CFLAGS) $$(SOURCES) $$(LDFLAGS) -lm -o $$@

measure.elf: $$(SOURCES) twip_config.h $api.h $cas.h mps2-an386.ld
	$$(CC) $$(CFLAGS) -DTWIP_MEASURE $$(SOURCES) $$(LDFLAGS) -lm -o $$@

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
