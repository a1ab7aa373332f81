# Asset targets for bakekit's samples. Each bake writes a depfile naming every file it read, so
# `make -C samples -j2` re-bakes only what changed (the top-level `make demo` calls this with OUT=out).
#
#   make -C samples                 # bake everything into samples/out
#   make -C samples regress         # bake into a scratch folder, compare with the committed references
BAKEKIT ?= bakekit
PYTHON  ?= python3
OUT     ?= out
DEPS    := $(OUT)/.deps
FLAGS   ?= --quiet
DEP      = --depfile $(DEPS)/$(@F).d

NORMALS := $(OUT)/rivets-normal.png $(OUT)/rivets-normal.exr $(OUT)/rivets-normal-directx.png
BUMPS   := $(OUT)/torus-bump-normal.png $(OUT)/torus.glb
DOT3    := $(OUT)/bricks_normal.png $(OUT)/quad_lv.glb $(OUT)/dot3_quad.png $(OUT)/torus_lv.glb $(OUT)/dot3_torus.png
CUBES   := $(OUT)/sky/cubemap.json $(OUT)/sky-cross.png $(OUT)/mirror_teapot.png $(OUT)/mirror_torus.png

ASSETS  := $(NORMALS) $(BUMPS) $(DOT3) $(CUBES)

.PHONY: all demo regress clean
all: $(ASSETS)

demo: $(ASSETS)
	@echo "bakekit demo wrote:"
	@for f in $(ASSETS); do printf '  %s\n' "$$f"; done

$(OUT) $(DEPS):
	@mkdir -p $@

# -- bakekit normal: the rivet plate -------------------------------------------------------------------
$(OUT)/rivets-normal.png: rivets-height.png | $(OUT) $(DEPS)
	$(BAKEKIT) normal $< -o $@ --strength 12 --edges wrap --method central4 $(FLAGS) $(DEP)

$(OUT)/rivets-normal.exr: rivets-height.png | $(OUT) $(DEPS)
	$(BAKEKIT) normal $< -o $@ --strength 12 --method spectral $(FLAGS) $(DEP)

$(OUT)/rivets-normal-directx.png: rivets-height.png | $(OUT) $(DEPS)
	$(BAKEKIT) normal $< -o $@ --strength 12 --edges wrap --y-down $(FLAGS) $(DEP)

# -- bakekit bump: an analytic bump on a torus, with the mesh that carries its exact frame --------------
$(OUT)/torus-bump-normal.png $(OUT)/torus.glb &: | $(OUT) $(DEPS)
	$(BAKEKIT) bump --surface torus --bump "0.01*sin(32*pi*u)*sin(8*pi*v)" --size 1024x512 \
	  -o $(OUT)/torus-bump-normal.png --mesh $(OUT)/torus.glb $(FLAGS) --depfile $(DEPS)/torus-bump.d

# -- DOT3: bricks, light vectors, the seed's bump-mapped quad and torus lit by a point light -----------
$(OUT)/bricks_height.png $(OUT)/bricks_color.png &: make_bricks.py | $(OUT)
	$(PYTHON) make_bricks.py $(OUT)

$(OUT)/bricks_normal.png: $(OUT)/bricks_height.png | $(DEPS)
	$(BAKEKIT) normal $< -o $@ --strength 6 --edges wrap $(FLAGS) $(DEP)

$(OUT)/quad_lv.glb: | $(OUT) $(DEPS)
	$(BAKEKIT) lightvec plane --light 0.25,0.3,0.45 --uv-scale 2 2 -o $@ $(FLAGS) $(DEP)

$(OUT)/dot3_quad.png: $(OUT)/quad_lv.glb $(OUT)/bricks_normal.png $(OUT)/bricks_color.png
	$(BAKEKIT) preview $< --normal-map $(OUT)/bricks_normal.png --color $(OUT)/bricks_color.png \
	  --eye 0,-0.9,1.3 --target 0,0,0 --fov 45 -o $@ $(FLAGS) $(DEP)

$(OUT)/torus_lv.glb: | $(OUT) $(DEPS)
	$(BAKEKIT) lightvec torus --tessellation 96x48 --light 1.6,2.0,2.4 --uv-scale 8 2 -o $@ $(FLAGS) $(DEP)

$(OUT)/dot3_torus.png: $(OUT)/torus_lv.glb $(OUT)/bricks_normal.png $(OUT)/bricks_color.png
	$(BAKEKIT) preview $< --normal-map $(OUT)/bricks_normal.png --color $(OUT)/bricks_color.png \
	  --eye 0,2.2,3.2 --target 0,0,0 --fov 40 -o $@ $(FLAGS) $(DEP)

# -- cube maps: the sky panorama to faces, a cross, and the seed's mirror teapot and torus -------------
$(OUT)/sky/cubemap.json: sky-latlong.exr | $(OUT) $(DEPS)
	$(BAKEKIT) cubemap $< -o $(OUT)/sky --filter area $(FLAGS) $(DEP)

$(OUT)/sky-cross.png: $(OUT)/sky/cubemap.json
	$(BAKEKIT) cubemap $(OUT)/sky --to hcross -o $@ $(FLAGS) $(DEP)

$(OUT)/mirror_teapot.png: $(OUT)/sky/cubemap.json
	$(BAKEKIT) preview teapot --tessellation 12 --envmap $(OUT)/sky --eye 3.5,3,7 --target 0.2,0,0 --fov 44 \
	  -o $@ $(FLAGS) $(DEP)

$(OUT)/mirror_torus.png: $(OUT)/sky/cubemap.json
	$(BAKEKIT) preview torus --tessellation 96x48 --envmap $(OUT)/sky --eye 0,2.2,3.2 --target 0,0,0 \
	  --reflect vertex --envmap-space eye -o $@ $(FLAGS) $(DEP)

clean:
	rm -rf $(OUT)

-include $(wildcard $(DEPS)/*.d)
