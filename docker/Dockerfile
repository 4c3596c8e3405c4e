# mrr-fdi services: one image, the `mrr` command as entry point (agent, supervisor, sim, dashboard, ...).
# Build from the repository root:  docker build -f docker/Dockerfile -t mrr-fdi .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1

WORKDIR /opt/mrr-fdi
COPY pyproject.toml README.md ./
COPY mrr_contract ./mrr_contract
COPY module_agent ./module_agent
COPY sim_bus ./sim_bus
COPY supervisor ./supervisor
COPY live_view ./live_view
COPY experiments ./experiments
COPY mrr_cli ./mrr_cli
COPY configs ./configs
# the sim extra brings pinocchio for the simulated bus; agents and supervisor do not need it
RUN pip install ".[sim]"

RUN useradd --create-home --uid 1000 mrr && mkdir -p /data && chown mrr /data
USER mrr
VOLUME ["/data"]
ENTRYPOINT ["mrr"]
CMD ["--help"]
