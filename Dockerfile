# exoffc dashboard: `exoffc serve` on port 8080 (the patient's screen on 8081), reachable from outside the container.
#
# Research software, not a medical device; the dashboard has no login and its STOP button is not
# an emergency stop. Read docs/safety.md before running this image anywhere but a lab network.
#
#   docker build -t exoffc .
#   docker run --rm --init -p 127.0.0.1:8080:8080 exoffc    # then open http://127.0.0.1:8080/
#
# tests/app/test_docker.py lints this file with hadolint and replays it outside Docker: the RUN steps
# after USER run as a non-root user in a fresh venv, then CMD and HEALTHCHECK run against each
# other. Keep one COPY per source, the install steps plain shell, and CMD/HEALTHCHECK in JSON form.
FROM python:3.11.13-slim-bookworm

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH

# No apt packages: the health check is Python (app/healthcheck.py), not curl.
RUN groupadd --system --gid 10001 exoffc \
    && useradd --system --uid 10001 --gid exoffc --create-home --home-dir /home/exoffc \
        --shell /usr/sbin/nologin exoffc \
    && install -d -o exoffc -g exoffc /opt/venv /srv/exoffc

WORKDIR /srv/exoffc
COPY --chown=exoffc:exoffc pyproject.toml pyproject.toml
COPY --chown=exoffc:exoffc README.md README.md
COPY --chown=exoffc:exoffc exoffc_core/ exoffc_core/
COPY --chown=exoffc:exoffc app/ app/
COPY --chown=exoffc:exoffc presets/ presets/

USER 10001:10001
# The loops' compiled parts (numba: the law, the simulated plant, the supervisor, the ticks) are compiled here, into the installed
# package's cache (-I: not the sources in the working directory), so the first start loads them (numba
# compiles them again on a host whose CPU differs).
RUN python -m venv /opt/venv \
    && pip install --no-cache-dir . \
    && /opt/venv/bin/python -I -m exoffc_core.cli.warm

EXPOSE 8080 8081
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-m", "exoffc_app.healthcheck", "--port", "8080"]

# Binding 0.0.0.0 is what makes the port reachable through `docker run -p`; serve refuses it
# without --allow-remote, and with it prints a warning on stderr that the dashboard has no login.
CMD ["exoffc", "serve", "--host", "0.0.0.0", "--port", "8080", "--patient-port", "8081", "--allow-remote"]
