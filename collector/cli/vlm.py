"""The options every command that asks a vision-language model shares (`pool describe --auto`, `predict`,
`evaluate --method exp-force`), and the progress bar of a run of requests.

The endpoint is configured as the openai client is: ``--base-url`` or ``OPENAI_BASE_URL``, ``--api-key`` or
``OPENAI_API_KEY``; the model by ``--model`` or ``FORCEPOOL_VLM_MODEL``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Optional

import typer

from forcepool.collector.cli.support import err_console
from forcepool.protocols.errors import ConfigurationError

if TYPE_CHECKING:
    from forcepool.datasets.vlm_client import VlmEndpoint
    from forcepool.datasets.vlm_prompts import Prompt

__all__ = ["ApiKeyOption", "BaseUrlOption", "MaxRetriesOption", "ModelOption", "PromptOption", "TimeoutOption",
           "endpoint", "progress", "prompt_file"]

ModelOption = typer.Option(None, "--model", envvar="FORCEPOOL_VLM_MODEL", help="The vision-language model, as the "
                           "endpoint names it (e.g. Qwen/Qwen2.5-VL-7B-Instruct).")
BaseUrlOption = typer.Option(None, "--base-url", help="An OpenAI-compatible endpoint, e.g. http://localhost:8000/v1 "
                             "(default: OPENAI_BASE_URL, else OpenAI's).")
ApiKeyOption = typer.Option(None, "--api-key", help="The endpoint's API key (default: OPENAI_API_KEY; a local server "
                            "takes any).")
TimeoutOption = typer.Option(60.0, "--timeout-s", min=0.1, help="Seconds to wait for one answer.")
MaxRetriesOption = typer.Option(2, "--max-retries", min=0, help="Retries of a failed request, with backoff.")
PromptOption = typer.Option(None, "--prompt", help="A prompt file of your own (a copy of the built-in "
                            "exp_force.toml, edited; its version is recorded).")


def endpoint(model: Optional[str], base_url: Optional[str], api_key: Optional[str], timeout_s: float,
             max_retries: int, what: str = "--model") -> VlmEndpoint:
    """The VlmEndpoint of the options (ConfigurationError when no model is named)."""
    from forcepool.datasets.vlm_client import VlmEndpoint

    if not model:
        raise ConfigurationError(f"name the model to ask with {what} (or FORCEPOOL_VLM_MODEL)")
    return VlmEndpoint(model=model, base_url=base_url, api_key=api_key, timeout_s=timeout_s, max_retries=max_retries)


@contextmanager
def progress(total: int, what: str) -> Iterator[Callable[[str], None]]:
    """A progress bar on stderr for total requests; yields the callback that advances it by one (naming the item)."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  TextColumn("{task.fields[item]}"), console=err_console, transient=True) as bar:
        task = bar.add_task(what, total=total, item="")

        def advance(item: str) -> None:
            bar.update(task, advance=1, item=item)

        yield advance


def prompt_file(path: Optional[Path]) -> Prompt:
    """The loaded prompt file (the built-in one when path is None)."""
    from forcepool.datasets.vlm_prompts import load_prompt

    return load_prompt(path)
