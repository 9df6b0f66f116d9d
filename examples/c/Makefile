# Build the C example against freshly exported code:  make  (then ./build/main [t])
# PYTHON must see pga_casadi (installed, or PYTHONPATH=../.. from this directory).
PYTHON ?= python3
CC ?= cc
BUILD ?= build
CFLAGS ?= -std=c99 -Wall -Wextra -Werror -O2
GENERATED = $(BUILD)/panda_inverse_dynamics.c

all: $(BUILD)/main $(BUILD)/threads

$(GENERATED):
	$(PYTHON) -m pga_casadi.cli export --robot panda --order 2 --out $(BUILD) --no-compile

$(BUILD)/main: main.c $(GENERATED)
	$(CC) $(CFLAGS) -I$(BUILD) main.c $(GENERATED) -lm -o $@

$(BUILD)/threads: threads.c $(GENERATED)
	$(CC) $(CFLAGS) -pthread -I$(BUILD) threads.c $(GENERATED) -lm -o $@

run: $(BUILD)/main
	./$(BUILD)/main

clean:
	rm -rf $(BUILD)

.PHONY: all run clean
