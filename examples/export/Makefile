# The real-time harness of README.md: export a scenario's law and plant as C, build, run.
#
#   make                       # export paper-sim1 into gen/, build ./harness
#   make run                   # 10^6 control calls, free-running, with their timings
#   make SCENARIO=my.toml SET="--set controller.kp=300" GEN=build/gen BIN=build/harness
#
HERE := $(dir $(lastword $(MAKEFILE_LIST)))
SCENARIO ?= paper-sim1
SET ?=
FLEXJOINT ?= flexjoint
GEN ?= gen
BIN ?= harness
CC ?= cc
CFLAGS ?= -std=c99 -O2 -Wall -Wextra -Werror

SOURCES := $(GEN)/flexjoint_arm.c $(GEN)/flexjoint_arm_plant.c

$(BIN): $(HERE)main.c $(SOURCES)
	$(CC) $(CFLAGS) -I$(GEN) -o $@ $(HERE)main.c $(SOURCES) -lm

$(GEN)/flexjoint_arm_plant.c: $(GEN)/flexjoint_arm.c

$(GEN)/flexjoint_arm.c:
	$(FLEXJOINT) export $(SCENARIO) --format c --name arm --out $(GEN) --force $(SET)

run: $(BIN)
	./$(BIN) --calls 1000000

clean:
	rm -rf $(GEN) $(BIN)

.PHONY: run clean
