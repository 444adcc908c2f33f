"""``python -m train {fit,validate,...} --config configs/train/NAME.yaml``: LightningCLI for RefineNet."""

from mirrorstereo.refine.lightning import main

if __name__ == "__main__":
    main()
