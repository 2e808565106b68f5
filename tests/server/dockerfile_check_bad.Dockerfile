# A Dockerfile that breaks every rule dockerfile_check.sh enforces (its failure test).
FROM ubuntu:24.04
RUN scripts/install-deps.sh && apt-get install -y curl
RUN scripts/bench.sh
RUN scripts/missing.sh
CMD ["fdtune", "healthcheck"]
USER root
