# vgd_ros: set-up from nothing (no ROS installation needed), tests and the demo.
#
#   make setup   .venv with pinned ROS 2 wheels and libraries, vgd_msgs and tf2_msgs built and
#                installed into it, vgd_ros installed (editable), its compiled kernels built
#                into numba's cache. Idempotent: stamps under .venv/.
#   make test    set-up, then the test suite.
#   make demo    set-up, then the main job on the default synthetic capture.

PYTHON ?= python3
VENV := $(CURDIR)/.venv
VPY := $(VENV)/bin/python
SITE := $(VENV)/lib/python3.11/site-packages
MSG_BUILD := $(CURDIR)/build
DEMO_OUT ?= results/demo

MSG_SOURCES := $(wildcard msg_defs/msg/*.msg) msg_defs/CMakeLists.txt msg_defs/package.xml
TF2_SOURCES := $(wildcard msg_defs_tf2/msg/*.msg) msg_defs_tf2/CMakeLists.txt msg_defs_tf2/package.xml
# Modules with numba kernels: numba's cache of a module goes stale when its source changes.
KERNEL_SOURCES := $(shell grep -rl --include='*.py' 'numba.njit' vgd_ros) vgd_ros/warmup.py

.PHONY: setup test demo lint clean

setup: $(VENV)/.stamp-kernels

$(VENV)/.stamp-python:
	$(PYTHON) -m venv $(VENV)
	touch $@

$(VENV)/.stamp-deps: requirements.txt constraints.txt $(VENV)/.stamp-python
	$(VPY) -m pip install --disable-pip-version-check -q -r requirements.txt -c constraints.txt
	touch $@

# An interface package is built with plain cmake against the venv as prefix and installed
# into it: its libraries land in .venv/lib, which the ROS wheels' start-up hook puts on the
# library path, and its Python package in site-packages. Only the C and Python interfaces
# (PYTHON_ONLY: rclpy is their only client here; a colcon build makes the C++ ones too), on
# every core. $(1): source folder, $(2): package.
define build_interfaces
	rm -rf $(MSG_BUILD)/$(2) && mkdir -p $(MSG_BUILD)/$(2)
	cd $(MSG_BUILD)/$(2) && \
	  export CMAKE_PREFIX_PATH=$(VENV) AMENT_PREFIX_PATH=$(VENV) PATH=$(VENV)/bin:$$PATH \
	    LD_LIBRARY_PATH=$(VENV)/lib:$$(ls -d $(SITE)/ros_*.libs | tr '\n' ':') && \
	  cmake $(CURDIR)/$(1) -DCMAKE_INSTALL_PREFIX=$(VENV) -DPython3_EXECUTABLE=$(VPY) \
	    -DBUILD_TESTING=OFF -DVGD_MSGS_PYTHON_ONLY=ON > cmake.log 2>&1 \
	    || { tail -30 cmake.log; exit 1; } ; \
	  $(MAKE) -j$$(nproc) install > build.log 2>&1 || { tail -30 build.log; exit 1; }
endef

$(VENV)/.stamp-msgs: $(MSG_SOURCES) $(VENV)/.stamp-deps
	$(call build_interfaces,msg_defs,vgd_msgs)
	touch $@

# tf2_msgs has no wheel: its one message (TFMessage, of /tf and /tf_static) is built the same
# way.
$(VENV)/.stamp-tf2_msgs: $(TF2_SOURCES) $(VENV)/.stamp-deps
	$(call build_interfaces,msg_defs_tf2,tf2_msgs)
	touch $@

# setup.cfg puts the executables in .venv/lib/vgd_ros, where `ros2 run vgd_ros <node>` looks;
# the `vgd` command is linked into .venv/bin as well.
$(VENV)/.stamp-vgd_ros: setup.py setup.cfg package.xml $(VENV)/.stamp-msgs $(VENV)/.stamp-tf2_msgs
	$(VPY) -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
	ln -sf ../lib/vgd_ros/vgd $(VENV)/bin/vgd
	touch $@

# The kernels compiled once here (a minute or two), into numba's cache in vgd_ros's
# __pycache__ folders, where the first `vgd run` or node of this checkout finds them.
$(VENV)/.stamp-kernels: $(KERNEL_SOURCES) $(VENV)/.stamp-vgd_ros
	$(VPY) -m vgd_ros.warmup
	touch $@

test: setup
	$(VPY) -m pytest test

demo: setup
	$(VENV)/bin/vgd demo --out $(DEMO_OUT)

lint: setup
	$(VENV)/bin/ruff check vgd_ros test bench
	$(VENV)/bin/ruff format --check vgd_ros test bench

clean:
	rm -rf $(VENV) build install log results *.egg-info
