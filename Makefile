# The commands a developer runs; see README.md.
.PHONY: env test demo package package-all clean

env:
	tools/devenv.sh .venv requirements/dev.txt requirements/oracle.txt
	tools/devenv.sh .venv45 requirements/dev-bpy45.txt

test: env
	tools/run_tests.sh

demo: env
	tools/demo.sh

package: env
	.venv/bin/python tools/package.py --platforms linux-x64

package-all: env
	.venv/bin/python tools/package.py --platforms linux-x64,windows-x64,macos-arm64

clean:
	rm -rf build dist out
