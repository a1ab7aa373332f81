# Asset targets for bakekit's samples. Each bake writes a depfile naming every file it read, so
# `make -C samples -j2` re-bakes only what changed (the top-level `make demo` calls this with OUT=out).
#
#   make -C samples                 # bake everything into samples/out
#   make -C samples regress         # bake into a scratch folder, compare with the committed references
#   make -C samples references      # refresh those references (deliberately)
BAKEKIT ?= bakekit
PYTHON  ?= python3
OUT     ?= out
DEPS    := $(OUT)/.deps
FLAGS   ?= --quiet
DEP      = --depfile $(DEPS)/$(@F).d

NORMALS := $(OUT)/rivets-normal.png $(OUT)/rivets-normal.exr $(OUT)/rivets-normal-directx.png
BUMPS   := $(OUT)/torus-bump-normal.png $(OUT)/torus.glb
MESHES  := $(OUT)/sphere-normal.png $(OUT)/sphere-low.glb $(OUT)/sphere-preview.png
DOT3    := $(OUT)/bricks_normal.png $(OUT)/quad_lv.glb $(OUT)/dot3_quad.png $(OUT)/torus_lv.glb $(OUT)/dot3_torus.png
CUBES   := $(OUT)/sky/cubemap.json $(OUT)/sky-cross.png $(OUT)/mirror_teapot.png $(OUT)/mirror_torus.png

ASSETS  := $(NORMALS) $(BUMPS) $(MESHES) $(DOT3) $(CUBES)

# The CI regression check: bake into a scratch folder and compare with the committed references, with
# tolerances that allow another machine's floating point but catch any real change of convention.
REF      := reference
SCRATCH  ?= $(OUT)/regress
REGRESS  := rivets-normal.png torus-bump-normal.png dot3_quad.png sky/cubemap.json

.PHONY: all demo regress references clean pipeline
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

# -- bakekit mesh: a displaced sphere (HIGH, 130k triangles) baked onto a 32x16 UV sphere (LOW) -------
$(OUT)/high.ply $(OUT)/low.ply &: make_samples.py | $(OUT)
	$(PYTHON) make_samples.py --spheres $(OUT)

$(OUT)/sphere-normal.png $(OUT)/sphere-low.glb &: $(OUT)/high.ply $(OUT)/low.ply | $(DEPS)
	$(BAKEKIT) mesh $(OUT)/high.ply $(OUT)/low.ply -o $(OUT)/sphere-normal.png --size 1024 \
	  --low-out $(OUT)/sphere-low.glb $(FLAGS) --depfile $(DEPS)/sphere-normal.d

$(OUT)/sphere-preview.png: $(OUT)/sphere-low.glb $(OUT)/sphere-normal.png
	$(BAKEKIT) preview $(OUT)/sphere-low.glb --normal-map $(OUT)/sphere-normal.png --light 3,4,5 \
	  --light-vectors pixel --eye 0,0.8,3.2 --target 0,0,0 --fov 40 -o $@ $(FLAGS) $(DEP)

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

regress:
	@$(MAKE) --no-print-directory OUT=$(SCRATCH) $(addprefix $(SCRATCH)/,$(REGRESS))
	$(BAKEKIT) compare $(REF)/rivets-normal.png $(SCRATCH)/rivets-normal.png --kind normal --max-mean-deg 0.01 --max-deg 1
	$(BAKEKIT) compare $(REF)/torus-bump-normal.png $(SCRATCH)/torus-bump-normal.png --kind normal --max-mean-deg 0.01 --max-deg 1
	$(BAKEKIT) compare $(REF)/dot3_quad.png $(SCRATCH)/dot3_quad.png --kind image --max-abs 0.02 --max-rmse 0.002
	$(BAKEKIT) compare $(REF)/sky $(SCRATCH)/sky --kind cube --max-rel 0.001
	@echo "regress: every bake matches its reference"

# Refresh the references deliberately, after a change whose new output has been checked by eye.
references:
	@$(MAKE) --no-print-directory OUT=$(SCRATCH) $(addprefix $(SCRATCH)/,$(REGRESS))
	mkdir -p $(REF)/sky
	cp $(SCRATCH)/rivets-normal.png $(SCRATCH)/torus-bump-normal.png $(SCRATCH)/dot3_quad.png $(REF)/
	cp $(SCRATCH)/sky/* $(REF)/sky/

clean:
	rm -rf $(OUT)

-include $(wildcard $(DEPS)/*.d)

# -- the README's artist pipeline: named pairs, a cage, 4 samples, a miss mask, LOW out with tangents ---
PIPE := $(OUT)/pipeline
$(PIPE)/high.obj $(PIPE)/low.obj $(PIPE)/cage.obj &: make_pipeline.py
	$(PYTHON) make_pipeline.py $(PIPE)

$(PIPE)/normal.png $(PIPE)/miss.png $(PIPE)/low-baked.glb &: $(PIPE)/high.obj $(PIPE)/low.obj $(PIPE)/cage.obj | $(DEPS)
	$(BAKEKIT) mesh $(PIPE)/high.obj $(PIPE)/low.obj -o $(PIPE)/normal.png --size 512 --samples 4 \
	  --match-names --cage $(PIPE)/cage.obj --miss-mask $(PIPE)/miss.png --low-out $(PIPE)/low-baked.glb \
	  $(FLAGS) --depfile $(DEPS)/pipeline-normal.d

pipeline: $(PIPE)/normal.png $(PIPE)/miss.png $(PIPE)/low-baked.glb
	@echo "bakekit pipeline wrote $^"
