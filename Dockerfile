# One image for every role of the multi-machine demo: router, supplier services, coordinator.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY cosim_bus ./cosim_bus
RUN pip install --no-cache-dir .
COPY services ./services
COPY examples ./examples
ENTRYPOINT ["cosim"]
CMD ["--help"]
