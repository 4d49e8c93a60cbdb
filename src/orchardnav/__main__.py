"""``python -m orchardnav``: the ``orchardnav`` command, as torchrun's ``-m orchardnav`` starts it
on every rank (``torchrun --nproc-per-node N -m orchardnav train vae …``)."""

from orchardnav.cli.main import main

if __name__ == "__main__":
    main()
