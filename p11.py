import numpy as np, plumbline, signal, threading, time, os
cal=plumbline.Calibration.load("/work/main/assets/scene/truth.json")
big=plumbline.Camera.from_dict({"width":8000,"height":6000,"fx":7000.0,"fy":7000.0,"cx":4000.0,"cy":3000.0,"distortion":{"model":"division","lambda":-0.1}})
c=plumbline.Corrector(big,cal,backend="cpu")
f=np.random.default_rng(0).integers(0,255,(6000,8000,3),dtype=np.uint8)
t=time.perf_counter(); ref=c.correct(f,2,1); print("call", time.perf_counter()-t)
threading.Timer(0.1, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
t=time.perf_counter()
try:
    r=c.correct(f,2,1); print("returned normally after", time.perf_counter()-t); time.sleep(0.01); print("no KI?")
except KeyboardInterrupt:
    print("KeyboardInterrupt after", time.perf_counter()-t)
# after interrupt, still works?
print("still equal", np.array_equal(c.correct(f,2,1),ref))
# interrupted while waiting on a shared corrector held by another thread
def hold():
    for _ in range(3): c.correct(f,2,1)
th=threading.Thread(target=hold); th.start(); time.sleep(0.05)
threading.Timer(0.1, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
t=time.perf_counter()
try:
    c.correct(f,2,1); print("waiter returned", time.perf_counter()-t)
except KeyboardInterrupt:
    print("waiter KI after", time.perf_counter()-t)
th.join()
print("still equal", np.array_equal(c.correct(f,2,1),ref))
