# pdhp-lab in a container:
#   docker build -t pdhp-lab .
#   docker run --rm -p 127.0.0.1:8080:8080 pdhp-lab
# then open the URL with ?token=... that the lab prints (docker logs <container> shows it again).
# The lab binds 0.0.0.0 inside the container, so every connection needs that token.
FROM python:3.11-slim

ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1
WORKDIR /app

# dependencies first (one layer, rebuilt only when pyproject.toml changes)
COPY pyproject.toml README.md ./
RUN python -c "import subprocess, sys, tomllib; deps = tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']; subprocess.check_call([sys.executable, '-m', 'pip', 'install', *deps])"

# then the code
COPY pdhp_lab ./pdhp_lab
COPY presets ./presets
COPY static ./static
RUN python -m pip install --no-deps .

RUN useradd --create-home --uid 10001 lab
USER lab
ENV PDHP_LAB_DATA=/home/lab/.local/share/pdhp-lab
# compile the learner's kernels now, into the lab user's cache (~/.cache/pdhp-lab/numba: the
# package folder is not writable for this user), so that the first Train does not wait for it
RUN python -c "from pdhp_lab.learn import warm; print(f'pdhp-lab kernels compiled in {warm():.1f} s')"

EXPOSE 8080
# healthy = the lab answers HTTP; bound to 0.0.0.0 it needs its token, so a 403 answer counts too
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
  CMD python -c "import http.client as h; c = h.HTTPConnection('127.0.0.1', 8080, timeout=4); c.request('GET', '/'); c.getresponse()" || exit 1
CMD ["pdhp-lab", "serve", "--host", "0.0.0.0", "--port", "8080"]
