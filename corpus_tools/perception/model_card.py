"""The model card (README.md) `train-da` writes into a DA classifier folder.

Hugging Face tools show a model folder's README.md as its card; the YAML header names the
library and the pipeline task. Every figure and fact comes from the folder's metrics.json
values (`model_card(metrics)`), none is written here: labels, the training table and its
provenance (`tables.PROVENANCE_KEY`: "synthetic" for a corpus made by `corpus-tools synth`,
otherwise "unknown provenance"), sizes, the split protocol, test scores of the model, the TF-IDF
baseline and the majority class, the calibration (temperature, ECE), and how to use the folder.
"""

from __future__ import annotations

from typing import Any

#: The model card's file name in a model folder.
CARD_FILE = "README.md"


def _provenance(metrics: dict[str, Any]) -> tuple[str, bool]:
    """(the sentence saying where the training rows come from, whether they are synthetic)."""
    provenance = metrics.get("provenance")
    if not provenance:
        return "Unknown provenance: the table records none.", False
    kind, _, detail = provenance.partition(":")
    if kind != "synthetic":
        return f"Provenance: {provenance}.", False
    return (f"**Synthetic** (made by {detail.strip() or 'a generator'}): generated dialogue, not recorded speech, "
            "so the scores below measure the generator's language, not real users'."), True


def model_card(metrics: dict[str, Any]) -> str:
    """The card's Markdown text for a folder whose metrics.json holds `metrics`."""
    where, synthetic = _provenance(metrics)
    labels, majority, base, val = metrics["labels"], metrics["majority_class"], metrics["baseline"], metrics["val"]
    context = " with the previous turn as a second segment" if metrics.get("context") else ""
    text = ("normalised by the tokenizer itself (lower-case; no punctuation, fillers, cut-off fragments or "
            "repeated words; one spelling of backchannels), so raw transcripts can be passed as they are"
            if metrics["normalised"] else "read as given (no normalisation)")
    usage = ('classify({"text": utterance, "text_pair": previous_turn})  # "start" for a first turn'
             if context else 'classify("Um, where is the red cup?")')
    rows = (f"{metrics['n_train']} training (of which {metrics['n_train_augmented']} augmented copies), "
            f"{metrics['n_val']} validation, {metrics['n_test']} test")
    validation = (f"Validation: accuracy {val['accuracy']:.3f}, macro-F1 {val['macro_f1']:.3f} (best of the "
                  f"validations, step {metrics['best_step']} of {metrics['steps']}).")
    cal = metrics["calibration"]
    calibration = (f"Calibration: the probabilities `corpus-tools predict-da` and `DAClassifier` give are divided by "
                   f"a temperature of {cal['temperature']:.3f} fitted on the validation split (test ECE over "
                   f"{cal['ece_bins']} bins {cal['test_ece_before']:.3f} before, {cal['test_ece_after']:.3f} after; "
                   "`transformers.pipeline` gives the unscaled ones, with the same labels).")
    tokenizer = ("Load the tokenizer with `AutoTokenizer` (the folder's own class); `AlbertTokenizer` would rebuild "
                 "its normaliser and drop this one. `corpus-tools predict-da` gives the same labels.")
    use = ("Intended use: research on the Find-task interaction manager of corpus-tools, on English utterances of "
           "that task and label set" + (" (test figures from synthetic data)" if synthetic else "")
           + ". Not for other domains or languages, nor for decisions about people.")
    return "\n".join([
        "---", "library_name: transformers", "pipeline_tag: text-classification", "tags:",
        "- dialogue-act-classification", *(["- synthetic-data"] if synthetic else []), "---", "",
        "# Dialogue-act classifier", "",
        (f"Sequence classifier (backbone `{metrics['backbone']}`) of {len(labels)} dialogue acts, "
         f"trained by `corpus-tools train-da`{context}."), "",
        "## Training data", "",
        f"- Table: `{metrics['data']}`. {where}", f"- Rows: {rows}.",
        f"- Split: {metrics['split_protocol']}.", f"- Text: {text}.", "",
        "## Labels", "", ", ".join(f"`{label}`" for label in labels), "",
        f"## Evaluation (test split, {metrics['n_test']} rows)", "",
        "| model | accuracy | macro-F1 |", "|---|---|---|",
        f"| this model | {metrics['accuracy']:.3f} | {metrics['macro_f1']:.3f} |",
        f"| TF-IDF + logistic regression baseline | {base['accuracy']:.3f} | {base['macro_f1']:.3f} |",
        f"| majority class (`{majority['label']}`) | {majority['accuracy']:.3f} | |", "", validation, "", calibration, "",
        "## Use", "", "```python", "from transformers import pipeline",
        'classify = pipeline("text-classification", model="path/to/this/folder")', usage, "```", "",
        tokenizer, "", use, "",
    ])
