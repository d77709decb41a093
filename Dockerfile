# PLBA Console: the runtime exactly as the checked-in lock holds it, then the project itself.
#
# requirements.lock (pip-tools, `make lock`) pins every runtime dependency with its hashes,
# pip and setuptools among them; pip checks each file against them (--require-hashes).
# Its torch is the CPU build, torch==2.13.0+cpu, which is on PyTorch's CPU wheel index and
# not on PyPI: that index is added to PyPI for the pin to resolve (no CUDA build is ever
# pulled, and no torch is installed but the locked one). The lock was compiled for
# CPython 3.11 on linux/amd64 (its torch has that one wheel): build the image for it.
#
# Sessions run in Ray actors (PLBA_EXECUTOR=ray, the default: app.services.ray_sessions):
# the console starts a local Ray in the container at start and stops it at exit.
# docker-compose.yml gives Ray its shared memory and the console the time to stop.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1

WORKDIR /srv/plba

# The dependencies first, from the lock alone: this layer is rebuilt only when it changes.
COPY requirements.lock ./
RUN pip install --no-cache-dir --require-hashes \
        --extra-index-url https://download.pytorch.org/whl/cpu \
        -r requirements.lock

COPY pyproject.toml README.md ./
COPY app app
COPY sim sim
COPY models models
COPY db db
COPY frontend frontend
# The project itself, built with the locked setuptools, adding no dependency.
RUN pip install --no-cache-dir --no-deps --no-build-isolation .

EXPOSE 8000
CMD ["python", "-m", "app"]
