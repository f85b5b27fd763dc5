# The commands a developer runs; see README.md.
# Environments: .venv = Blender 4.5 LTS (Python 3.11, numpy 1.26, plus the reference packages the tests
# compare against), .venv52 = Blender 5.2 LTS and .venv53 = Blender 5.3 (Python 3.13, numpy 2), .venvfarm = the
# openjd CLI for the farm tier.
.PHONY: env env-main env52 env53 env-farm test demo package package-all clean

env: env-main env52 env53 env-farm

env-main:
	tools/devenv.sh 3.11 .venv requirements/dev-bpy45.txt requirements/oracle.txt

env52:
	tools/devenv.sh 3.13 .venv52 requirements/dev-bpy52.txt

env53:
	tools/devenv.sh 3.13 .venv53 requirements/dev-bpy53.txt

# the farm tier's engine tools (openjd CLI); the Slurm daemons come from Debian (tools/install_slurm.sh)
env-farm:
	tools/devenv.sh 3.11 .venvfarm requirements/farm.txt

# the three environments are built side by side; their time counts in the suite's wall time
# (tools/run_tests.sh prints both)
test:
	@t0=$$(date +%s); $(MAKE) --no-print-directory -j3 env && tools/install_readers.sh && tools/install_slurm.sh && CHARPHOTO_T0=$$t0 tools/run_tests.sh

demo: env-main
	tools/demo.sh

package: env-main
	.venv/bin/python tools/package.py --platforms linux-x64

# every zip is validated by Blender 4.5's validator while it is built, then by 5.2's and 5.3's
package-all: env
	.venv/bin/python tools/package.py --platforms linux-x64,windows-x64,macos-arm64
	.venv52/bin/python tools/package.py --validate dist/*-linux_x64.zip dist/*-windows_x64.zip dist/*-macos_arm64.zip
	.venv53/bin/python tools/package.py --validate dist/*-linux_x64.zip dist/*-windows_x64.zip dist/*-macos_arm64.zip

clean:
	rm -rf build/package dist out
