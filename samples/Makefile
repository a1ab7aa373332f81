# Asset targets for bakekit's samples. Each bake writes a depfile naming every file it read, so
# `make -C samples -j2` re-bakes only what changed (the top-level `make demo` calls this with OUT=out).
#
#   make -C samples                 # bake everything into samples/out
#   make -C samples regress         # bake into a scratch folder, compare with the committed references
BAKEKIT ?= bakekit
OUT     ?= out
DEPS    := $(OUT)/.deps
FLAGS   ?= --quiet

NORMALS := $(OUT)/rivets-normal.png $(OUT)/rivets-normal.exr $(OUT)/rivets-normal-directx.png

ASSETS  := $(NORMALS)

.PHONY: all demo regress clean
all: $(ASSETS)

demo: $(ASSETS)
	@echo "bakekit demo wrote:"
	@for f in $(ASSETS); do printf '  %s\n' "$$f"; done

$(OUT) $(DEPS):
	@mkdir -p $@

$(OUT)/rivets-normal.png: rivets-height.png | $(OUT) $(DEPS)
	$(BAKEKIT) normal $< -o $@ --strength 12 --edges wrap --method central4 $(FLAGS) --depfile $(DEPS)/$(@F).d

$(OUT)/rivets-normal.exr: rivets-height.png | $(OUT) $(DEPS)
	$(BAKEKIT) normal $< -o $@ --strength 12 --method spectral $(FLAGS) --depfile $(DEPS)/$(@F).d

$(OUT)/rivets-normal-directx.png: rivets-height.png | $(OUT) $(DEPS)
	$(BAKEKIT) normal $< -o $@ --strength 12 --edges wrap --y-down $(FLAGS) --depfile $(DEPS)/$(@F).d

clean:
	rm -rf $(OUT)

-include $(wildcard $(DEPS)/*.d)
