"""Robot config files: `configs/robots/*.yaml` -> the brain's `RobotConfig`, with each device's own section.

The `camera:` and `base:` sections are the driver's own (`driver` picks which keys they have, from the registries in
`agent.app.devices`), so a key of another device is an unknown key; `depth.sim_error` is the simulator's error model.
Every mistake in a file is reported at once, a line each. `robot_config_schema()` is the JSON Schema for editors.
`check_robot_config` is `gope config check`: the file, the model files its sources would load, the fallback text
reader, and whether the recognisers can read each POI's text.
"""

from __future__ import annotations

from dataclasses import field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

# The shipped configs are package data (configs/__init__.py): found in a checkout and an installed wheel alike.
# Named here too, beside the loader, for its callers.
from configs import DEFAULT_ROBOT_CONFIG, DEFAULT_WORLD, ROBOT_CONFIG_DIR, WORLD_DIR  # noqa: F401
from configs import WORLD_FILE_KEYS
from agent.app.devices import BASE_DRIVERS, CAMERA_DRIVERS
from agent.config import DepthConfig, RobotConfig
from agent.kernel.camera_config import PinholeCameraConfig
from agent.kernel.config_error import MISSING, ConfigError, display_path
from agent.kernel.validation import (build, check_kind, choice_of, invalid, read_yaml, schema_of,
                                     section)
from agent.perception.model_files import MODEL_FILES, model_folder
from agent.perception.model_hints import DEPTH_MODEL_HINT, EMBEDDING_MODEL_HINT, NORMAL_MODEL_HINT, OCR_MODEL_HINT
from agent.perception.scripts import LANGUAGE_FOR_SCRIPT, ctc_dictionary, known_characters, unread_characters
from agent.perception.text_normalize import canonical_text
from drivers.bases.create2_config import MAX_RATE_HZ as CREATE2_MAX_RATE_HZ
from mocks.sim_perception_config import SimDepthErrorConfig

if TYPE_CHECKING:
    from agent.perception.tesseract_reader import TesseractSetup


@section
class SimulatedDepthConfig(DepthConfig):
    sim_error: SimDepthErrorConfig = field(default_factory=SimDepthErrorConfig)


@section
class RobotConfigFile(RobotConfig):
    camera: choice_of(*(d.config for d in CAMERA_DRIVERS.values()))  # type: ignore[valid-type]
    base: choice_of(*(d.config for d in BASE_DRIVERS.values()))  # type: ignore[valid-type]
    depth: SimulatedDepthConfig = field(default_factory=SimulatedDepthConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.base.driver == "create2" and self.executor.rate_hz > CREATE2_MAX_RATE_HZ:
            raise invalid("executor.rate_hz", self.executor.rate_hz, "faster than the Create 2 streams its sensors "
                          f"(every 15 ms): use at most {CREATE2_MAX_RATE_HZ:g}")
        if self.depth.source == "stereo" and self.camera.driver == "opencv":
            raise invalid("depth.source", self.depth.source, "needs a stereo camera (camera.driver 'oak' or 'sim')")


def robot_config_schema() -> dict[str, Any]:
    """The JSON Schema of a robot config file."""
    schema = schema_of(RobotConfigFile)
    schema["properties"].pop("source", None)  # set by the loader, not a key of the file
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", **schema, "title": "GOPE robot config"}


def load_robot_config(path: str | Path) -> RobotConfigFile:
    """Load and validate one robot config. Raises ConfigError naming file, key and value of every mistake."""
    path = Path(path)
    data = read_yaml(path)
    check_kind(data, str(path), RobotConfigFile, "a robot config", {"a world file": WORLD_FILE_KEYS})
    if isinstance(data, dict) and "source" in data:
        raise ConfigError(str(path), "source", data["source"], "unknown key (the loader sets it to the file)")
    cfg = build(RobotConfigFile, {**data, "source": str(path)} if isinstance(data, dict) else data, str(path))
    problems = []
    camera = cfg.camera
    if isinstance(camera, PinholeCameraConfig) and camera.calibration_file \
            and not cfg.resolve(camera.calibration_file).is_file():
        problems.append(ConfigError(str(path), "camera.calibration_file", camera.calibration_file,
                                    f"file not found (looked at {cfg.resolve(camera.calibration_file)})"))
    for i, poi in enumerate(cfg.pois):
        for j, t in enumerate(poi.templates):
            if not cfg.resolve(t).is_file():
                problems.append(ConfigError(str(path), f"pois[{i}].templates[{j}]", t,
                                            f"template image not found (looked at {cfg.resolve(t)})"))
    if problems:
        raise ConfigError.of(problems)
    return cfg


def check_robot_config(path: str | Path, warn: Callable[[str], None] | None = None) -> RobotConfigFile:
    """`load_robot_config`, and every model file the config's depth source, normal source and perception would
    load must be a file. Existence only, nothing is loaded (a check stays fast); a file that is no usable model is
    found when the run loads it. The OCR models' cache is not required: a run fetches it on first use.

    A configured fallback reader must be installed. Then each POI's text against the characters the recognisers
    can output (their dictionaries, read from the files): a POI none of whose text they read is matched by its
    templates only, or, without templates, never (an error); `warn` is told each POI they read only in part or
    not at all, and when the recogniser's dictionary is not at hand to check against."""
    cfg = load_robot_config(path)
    p = cfg.perception
    # (key, path, hint, the setting that needs it or None): only the models the configured sources load
    models = []
    if cfg.depth.source == "monocular":  # on the sim camera a dry-run simulates the network when none is given
        models.append(("depth.monocular.model", cfg.depth.monocular.model, DEPTH_MODEL_HINT,
                       None if cfg.camera.driver == "sim" else "depth.source 'monocular'"))
    if p.normal_source == "model":
        models.append(("perception.normal_model", p.normal_model, NORMAL_MODEL_HINT, "perception.normal_source "
                                                                                     "'model'"))
    models += [("perception.det_model", p.det_model, OCR_MODEL_HINT, None),
               ("perception.rec_model", p.rec_model, OCR_MODEL_HINT, None),
               ("perception.embedding_model", p.embedding_model, EMBEDDING_MODEL_HINT, None)]
    problems = []
    for key, model, hint, needed_by in models:
        if not model and needed_by:
            problems.append(ConfigError(str(path), key, MISSING, f"missing key: {needed_by} needs it; {hint}"))
        elif model and not cfg.resolve(model).is_file():
            problems.append(ConfigError(str(path), key, model,
                                        f"no file at {display_path(cfg.resolve(model))}; {hint}"))
    setup = problem = None
    if p.fallback_reader:  # Tesseract's module (subprocess, tempfile) loads for a config that uses it only: a check
        from agent.perception.tesseract_reader import find_tesseract, unavailable  # stays fast

        setup = find_tesseract()
        problem = unavailable(setup, p.fallback_reader.languages)
    if problem:
        problems.append(ConfigError(str(path), "perception.fallback_reader.languages",
                                    list(p.fallback_reader.languages), problem))
    elif cfg.pois:  # (with the fallback reader unusable, what it would read is unknown)
        problems += _unreadable_poi_texts(cfg, str(path), setup, warn or (lambda line: None))
    if problems:
        raise ConfigError.of(problems)
    return cfg


def _unreadable_poi_texts(cfg: RobotConfigFile, path: str, setup: TesseractSetup | None,
                          warn: Callable[[str], None]) -> list[ConfigError]:
    """The POIs whose text has characters no configured recogniser can output: a warning each, an error for one
    that is then never matched (nothing of its text is read, no templates)."""
    p = cfg.perception
    rec = (cfg.resolve(p.rec_model) if p.rec_model else
           model_folder(cfg.resolve(p.model_dir) if p.model_dir else None) / MODEL_FILES["rec"].file)
    if not rec.is_file():
        if not p.rec_model:  # (a configured one that is missing is an error already)
            warn(f"{path}: pois: not checked against what the text recogniser reads: its model is not fetched yet "
                 f"(gope models fetch)")
        return []
    try:
        dictionary = ctc_dictionary(rec)
    except (OSError, ValueError) as exc:
        warn(f"{path}: pois: not checked against what the text recogniser reads: {exc}")
        return []
    readers = rec.name
    if p.fallback_reader and setup is not None:
        from agent.perception.tesseract_reader import language_dictionary  # (loaded with `setup`)

        dictionary += [c for language in p.fallback_reader.languages
                       for c in language_dictionary(setup.traineddata(language))]
        readers += f", tesseract {'+'.join(p.fallback_reader.languages)}"
    known = known_characters(dictionary)
    problems = []
    for i, poi in enumerate(cfg.pois):
        missing = unread_characters(poi.text, known)
        if not missing:
            continue
        what = ", ".join(f"{script} {chars!r}" for script, chars in missing.items())
        languages = sorted({LANGUAGE_FOR_SCRIPT[s] for s in missing if s in LANGUAGE_FOR_SCRIPT})
        reader = (f"perception.fallback_reader {{kind: tesseract, languages: [{', '.join(languages)}]}}" if languages
                  else "a perception.fallback_reader with a language that reads it")
        read = "".join(c for c in canonical_text(poi.text) if c in known)
        where = f"{path}: pois[{i}] {poi.name!r}: no configured recogniser ({readers}) reads {what}"
        if read:
            warn(f"{where}: only {read!r} of its text can match; {reader} would read the rest")
        elif poi.templates:
            warn(f"{where}: it is matched by its templates only; {reader} would read its text")
        else:
            problems.append(ConfigError(path, f"pois[{i}].text", poi.text,
                                        f"POI {poi.name!r}: no templates, and no recogniser reads {what}: never "
                                        f"matched; add templates or a fallback_reader"
                                        f"{' with languages [' + ', '.join(languages) + ']' if languages else ''}"))
    return problems
